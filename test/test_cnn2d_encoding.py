"""The 2D-CNN's skeleton image against a per-element reference of the paper's formula."""

import numpy as np
import pytest

from skobj_ros.encoding import (build_skeleton_image_pipeline, coordinate_range, HEATMAP_EPS,
                                main_person, SelectObjects, skeleton_image, SkeletonImage)
from skobj_ros.encoding.skeleton_image import PIXEL_CENTER
from skobj_ros.layout import LEFT_WRIST, NUM_JOINTS, RIGHT_WRIST

C_MIN, C_MAX = -50.0, 1900.0
NUM_CLASSES = 7


def reference_image(points, valid, c_min, c_max):
    """Return the image one element at a time: u = 255 (v - c_min) / (c_max - c_min), clipped."""
    frames, rows = valid.shape
    image = np.zeros((3, rows, frames), np.float64)
    for t in range(frames):
        for r in range(rows):
            if not valid[t, r] or not np.all(np.isfinite(points[t, r])):
                continue
            for channel in range(2):
                u = 255.0 * (points[t, r, channel] - c_min) / (c_max - c_min)
                image[channel, r, t] = min(255.0, max(0.0, u))
    return image


def reference_fill(points, valid):
    """Fill each missing joint from its nearest valid frame (the earlier one on a tie; loops)."""
    points, out = np.array(points, np.float64), np.array(valid)
    frames, rows = valid.shape
    for r in range(rows):
        seen = [t for t in range(frames) if valid[t, r]]
        for t in range(frames):
            if seen and not valid[t, r]:
                nearest = min(seen, key=lambda s: (abs(s - t), s))
                points[t, r] = points[nearest, r]
                out[t, r] = True
    return points, out


def reference_most_relevant(kp, kp_score, xy, score, cls, threshold, num_classes):
    """Pick, per frame and class, the instance nearest to both wrists (loops, one person)."""
    frames = xy.shape[0]
    rows = np.zeros((frames, num_classes, 2))
    ok = np.zeros((frames, num_classes), bool)
    for t in range(frames):
        hands = kp_score[t, LEFT_WRIST] > 0 and kp_score[t, RIGHT_WRIST] > 0
        for c in range(num_classes):
            best, best_cost = None, None
            for k in range(xy.shape[1]):
                if cls[t, k] != c or score[t, k] < threshold:
                    continue
                if hands:
                    cost = (np.hypot(*(xy[t, k] - kp[t, LEFT_WRIST]))
                            + np.hypot(*(xy[t, k] - kp[t, RIGHT_WRIST])))
                else:
                    cost = -score[t, k]  # no wrists: the most confident instance
                if best is None or cost < best_cost:
                    best, best_cost = k, cost
            if best is not None:
                rows[t, c] = xy[t, best]
                ok[t, c] = True
    return rows, ok


def random_clip(rng, frames=40, persons=2, instances=12, missing=0.2):
    """Return a clip with missing joints, several instances per class, out-of-range points."""
    kp = rng.uniform(-200, 2100, (persons, frames, NUM_JOINTS, 2)).astype(np.float32)
    kp_score = rng.uniform(0.05, 1.0, (persons, frames, NUM_JOINTS)).astype(np.float32)
    kp_score[rng.random(kp_score.shape) < missing] = 0.0
    kp_score[:-1] *= 0.5  # the last person is the main person: more confident joints
    # Both wrists of the main person missing in some frames, one wrist in others.
    kp_score[-1, :5, [LEFT_WRIST, RIGHT_WRIST]] = 0.0
    kp_score[-1, 5:8, LEFT_WRIST] = 0.0
    xy = rng.uniform(0, 1920, (frames, instances, 2)).astype(np.float32)
    cls = rng.integers(-1, NUM_CLASSES, (frames, instances))
    cls[:, :3] = 1  # always at least three legs
    score = rng.uniform(0.0, 1.0, (frames, instances)).astype(np.float32)
    score[cls < 0] = 0.0
    return {'keypoint': kp, 'keypoint_score': kp_score, 'object_xy': xy,
            'object_score': score, 'object_class': cls.astype(np.int64),
            'img_shape': (1080, 1920), 'total_frames': frames}


def test_skeleton_image_equals_per_element_formula():
    rng = np.random.default_rng(0)
    points = rng.uniform(-300, 2300, (33, 24, 2))
    valid = rng.random((33, 24)) > 0.3
    points[3, 4] = np.nan                       # non-finite: treated as missing
    valid[3, 4] = True
    image = skeleton_image(points, valid, C_MIN, C_MAX)
    assert image.dtype == np.float32 and image.shape == (3, 24, 33)
    np.testing.assert_allclose(image, reference_image(points, valid, C_MIN, C_MAX), atol=1e-4)
    assert image.min() >= 0 and image.max() <= 255
    assert np.all(image[2] == 0)                                 # B is empty
    assert np.all(image[:, ~valid.T] == 0)                      # missing: black


def test_skeleton_image_checks_its_inputs():
    with pytest.raises(ValueError, match='c_min < c_max'):
        skeleton_image(np.zeros((2, 3, 2)), np.ones((2, 3), bool), 5.0, 5.0)
    with pytest.raises(ValueError, match='points'):
        skeleton_image(np.zeros((2, 3, 3)), np.ones((2, 3), bool), 0.0, 1.0)


def test_main_person_is_the_most_confident_track():
    score = np.zeros((3, 4, NUM_JOINTS), np.float32)
    score[0] = 0.9           # confident, but only in one frame below
    score[0, 1:] = 0.0
    score[1] = 0.4           # everywhere: larger sum
    score[2] = HEATMAP_EPS / 2  # many joints, all below the threshold: counts 0
    assert main_person(score) == 1
    assert main_person(np.zeros((0, 4, NUM_JOINTS))) is None
    assert main_person(np.ones((2, 3, NUM_JOINTS))) == 0  # tie: the first


def test_rows_equal_reference_with_objects_and_missing_wrists():
    rng = np.random.default_rng(1)
    for seed in range(5):
        clip = random_clip(np.random.default_rng(seed))
        threshold = 0.3
        pipeline = build_skeleton_image_pipeline(C_MIN, C_MAX, (64, 80), modality='both',
                                                 object_score_threshold=threshold)
        out = pipeline(dict(clip))
        person = main_person(clip['keypoint_score'])
        assert person == 1
        kp, kp_score = clip['keypoint'][person], clip['keypoint_score'][person]
        obj, obj_ok = reference_most_relevant(kp, kp_score, clip['object_xy'],
                                              clip['object_score'], clip['object_class'],
                                              threshold, NUM_CLASSES)
        joints, joints_ok = reference_fill(kp, kp_score >= HEATMAP_EPS)
        points = np.concatenate([joints, obj], axis=1)
        valid = np.concatenate([joints_ok, obj_ok], axis=1)
        expected = reference_image(points, valid, C_MIN, C_MAX)
        assert out['skeleton_image'].shape == (3, NUM_JOINTS + NUM_CLASSES, clip['total_frames'])
        np.testing.assert_allclose(out['skeleton_image'], expected, atol=1e-3)
        assert out['imgs'].shape == (3, 64, 80) and out['imgs'].dtype == np.float32
    del rng


def test_most_relevant_is_the_pc3d_selection():
    # The 2D-CNN's object rows hold exactly what PC3D's most_relevant mode keeps.
    clip = random_clip(np.random.default_rng(7), persons=1)
    kept = SelectObjects('most_relevant', 0.1)(clip)
    image = SkeletonImage(C_MIN, C_MAX, (32, 32), 'objects')
    rows, valid = image.rows(kept)
    frame, slot = np.nonzero(kept['object_class'] >= 0)
    np.testing.assert_array_equal(rows[frame, kept['object_class'][frame, slot]],
                                  clip['object_xy'][frame, slot])
    assert valid.sum() == len(frame)
    # One leg near both wrists wins over a more confident leg far away.
    frames = 3
    kp = np.zeros((1, frames, NUM_JOINTS, 2), np.float32)
    kp[0, :, LEFT_WRIST] = (500, 500)
    kp[0, :, RIGHT_WRIST] = (520, 500)
    near, far = (510, 505), (1500, 900)
    clip = {'keypoint': kp, 'keypoint_score': np.ones((1, frames, NUM_JOINTS), np.float32),
            'object_xy': np.array([[far, near]] * frames, np.float32),
            'object_score': np.array([[0.99, 0.5]] * frames, np.float32),
            'object_class': np.ones((frames, 2), np.int64), 'img_shape': (1080, 1920),
            'total_frames': frames}
    out = build_skeleton_image_pipeline(0.0, 1920.0, (32, 32), modality='objects')(clip)
    leg = out['skeleton_image'][:, 1]
    np.testing.assert_allclose(leg[0], 255 * 510 / 1920, rtol=1e-6)
    np.testing.assert_allclose(leg[1], 255 * 505 / 1920, rtol=1e-6)
    # Without wrists the most confident instance is kept.
    clip['keypoint_score'][0, :, [LEFT_WRIST, RIGHT_WRIST]] = 0
    out = build_skeleton_image_pipeline(0.0, 1920.0, (32, 32), modality='objects')(clip)
    np.testing.assert_allclose(out['skeleton_image'][0, 1], 255 * 1500 / 1920, rtol=1e-6)


def test_resize_is_opencv_bilinear_and_centered():
    import cv2
    clip = random_clip(np.random.default_rng(3), frames=17)
    out = build_skeleton_image_pipeline(C_MIN, C_MAX, (224, 224))(clip)
    small = out['skeleton_image']
    expected = cv2.resize(small.transpose(1, 2, 0).copy(), (224, 224),
                          interpolation=cv2.INTER_LINEAR).transpose(2, 0, 1) - PIXEL_CENTER
    np.testing.assert_allclose(out['imgs'], expected, atol=1e-4)
    assert np.all(out['imgs'][2] == -PIXEL_CENTER)


def test_modalities_rows_and_clips_without_streams():
    clip = random_clip(np.random.default_rng(4), frames=9)
    for modality, rows in (('skeleton', NUM_JOINTS), ('objects', NUM_CLASSES),
                           ('both', NUM_JOINTS + NUM_CLASSES)):
        out = build_skeleton_image_pipeline(C_MIN, C_MAX, (32, 32), modality)(dict(clip))
        assert out['skeleton_image'].shape == (3, rows, 9)
    bare = {'img_shape': (1080, 1920), 'total_frames': 5}
    out = build_skeleton_image_pipeline(C_MIN, C_MAX, (32, 32), 'both')(bare)
    assert np.all(out['skeleton_image'] == 0)
    with pytest.raises(ValueError, match='most_relevant'):
        build_skeleton_image_pipeline(C_MIN, C_MAX, object_mode='all')


def test_train_pipeline_is_seeded_and_does_not_write_inputs():
    clip = random_clip(np.random.default_rng(5))
    before = {k: np.copy(v) for k, v in clip.items() if isinstance(v, np.ndarray)}
    a = build_skeleton_image_pipeline(C_MIN, C_MAX, (48, 48), train=True, rng=3)
    b = build_skeleton_image_pipeline(C_MIN, C_MAX, (48, 48), train=True, rng=3)
    outs = [a(dict(clip)) for _ in range(4)]
    for out in outs:
        np.testing.assert_array_equal(out['imgs'], b(dict(clip))['imgs'])
    assert len({round(o['rotation'], 6) for o in outs}) == 4
    for key, value in before.items():
        np.testing.assert_array_equal(clip[key], value)
    test = build_skeleton_image_pipeline(C_MIN, C_MAX, (48, 48))
    np.testing.assert_array_equal(test(dict(clip))['imgs'], test(dict(clip))['imgs'])


def test_coordinate_range_covers_valid_joints_only():
    clip = random_clip(np.random.default_rng(6))
    clip['keypoint'][0, 0, 0] = (-5000, 9000)
    clip['keypoint_score'][0, 0, 0] = 0.0       # missing: ignored
    low, high = coordinate_range([clip])
    ok = clip['keypoint_score'] >= HEATMAP_EPS
    assert low == pytest.approx(clip['keypoint'][ok].min())
    assert high == pytest.approx(clip['keypoint'][ok].max())
    with pytest.raises(ValueError, match='no valid joint'):
        coordinate_range([{'total_frames': 3}])


def test_a_missed_joint_is_drawn_where_it_was_nearest_seen():
    """A joint missed in some frames takes its nearest seen frame; one never seen stays black."""
    frames = 5
    kp = np.zeros((1, frames, NUM_JOINTS, 2), np.float32)
    kp[0, :, :, 0] = np.arange(frames)[:, None] * 100.0 + 100.0
    kp[0, :, :, 1] = 300.0
    score = np.ones((1, frames, NUM_JOINTS), np.float32)
    score[0, 1:4, LEFT_WRIST] = 0.0   # missed in frames 1-3: 1 <- 0, 2 <- 0 (tie), 3 <- 4
    score[0, :, RIGHT_WRIST] = 0.0    # never seen in the window
    clip = {'keypoint': kp, 'keypoint_score': score, 'total_frames': frames,
            'img_shape': (1080, 1920)}
    image = SkeletonImage(C_MIN, C_MAX, (32, 32), 'skeleton')(clip)['skeleton_image']
    red = 255.0 * (kp[0, :, LEFT_WRIST, 0] - C_MIN) / (C_MAX - C_MIN)
    np.testing.assert_allclose(image[0, LEFT_WRIST], red[[0, 0, 0, 4, 4]], atol=1e-4)
    assert not image[:, RIGHT_WRIST].any()


def test_a_smaller_camera_with_the_same_view_gives_the_same_image():
    """Points are measured against a 1920-pixel side: the colours do not depend on the camera."""
    clip = random_clip(np.random.default_rng(3))
    small = dict(clip, keypoint=clip['keypoint'] * (2 / 3), object_xy=clip['object_xy'] * (2 / 3),
                 img_shape=(720, 1280))
    encode = build_skeleton_image_pipeline(C_MIN, C_MAX, (64, 80), modality='both')
    np.testing.assert_allclose(encode(dict(small))['skeleton_image'],
                               encode(dict(clip))['skeleton_image'], atol=1e-3)
    # ... and the training range is measured the same way
    assert coordinate_range([small]) == pytest.approx(coordinate_range([clip]))
