"""Tests for skobj_ros.encoding: heatmaps against a per-point reference, transforms, pipelines."""

import copy

import numpy as np
import pytest

from skobj_ros.encoding import (build_pipeline, Compose, encode_clip, Flip, gaussian_heatmaps,
                                GenerateHeatmaps, PoseCompact, RandomResizedCrop, Resize,
                                SelectObjects, UniformSampleFrames)
from skobj_ros.encoding.reference import reference_joint_heatmaps
from skobj_ros.layout import LEFT_WRIST, RIGHT_WRIST


def make_clip(persons=2, frames=6, objects=3, img_shape=(480, 640), seed=0, joints=17):
    """Return a random clip dict in the package's convention."""
    rng = np.random.default_rng(seed)
    h, w = img_shape
    kp = np.stack([rng.uniform(0.2 * w, 0.8 * w, (persons, frames, joints)),
                   rng.uniform(0.2 * h, 0.8 * h, (persons, frames, joints))], -1)
    score = rng.uniform(0.2, 1.0, (persons, frames, joints))
    obj_xy = np.stack([rng.uniform(0.1 * w, 0.9 * w, (frames, objects)),
                       rng.uniform(0.1 * h, 0.9 * h, (frames, objects))], -1)
    obj_score = rng.uniform(0.05, 1.0, (frames, objects))
    obj_class = rng.integers(0, 7, (frames, objects))
    return {
        'keypoint': kp.astype(np.float32),
        'keypoint_score': score.astype(np.float32),
        'object_xy': obj_xy.astype(np.float32),
        'object_score': obj_score.astype(np.float32),
        'object_class': obj_class.astype(np.int64),
        'img_shape': img_shape,
        'total_frames': frames,
    }


def one_frame_clip(kp, kp_score, obj_xy, obj_score, obj_class, img_shape=(480, 640)):
    """Build a clip from per-frame lists: kp [M, V, 2], objects [K, ...]."""
    return {
        'keypoint': np.asarray(kp, np.float32).reshape(-1, 1, 17, 2),
        'keypoint_score': np.asarray(kp_score, np.float32).reshape(-1, 1, 17),
        'object_xy': np.asarray(obj_xy, np.float32).reshape(1, -1, 2),
        'object_score': np.asarray(obj_score, np.float32).reshape(1, -1),
        'object_class': np.asarray(obj_class, np.int64).reshape(1, -1),
        'img_shape': img_shape,
        'total_frames': 1,
    }


# --------------------------------------------------------------------------- heatmaps

@pytest.mark.parametrize('sigma', [0.6, 0.35, 1.0, 1.7])
@pytest.mark.parametrize('seed', range(3))
def test_heatmaps_match_reference_on_random_inputs(sigma, seed):
    rng = np.random.default_rng(seed)
    shape = (23, 31)
    persons, frames, joints = 3, 4, 5
    kp = np.stack([rng.uniform(-6, shape[1] + 6, (persons, frames, joints)),
                   rng.uniform(-6, shape[0] + 6, (persons, frames, joints))], -1)
    kp = kp.astype(np.float32)
    kp[0, 0, 0] = kp[1, 0, 0] + 0.7      # overlapping persons of the same joint
    score = rng.uniform(-0.5, 1.6, (persons, frames, joints)).astype(np.float32)
    score[2, 1, :2] = 1e-3               # exactly eps (as float32) is drawn
    score[2, 2, :2] = 0.0
    got = gaussian_heatmaps(kp, score, shape, sigma=sigma)
    want = reference_joint_heatmaps(kp, score, shape, sigma=sigma)
    assert got.dtype == np.float32 and got.shape == (frames, joints) + shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    assert got.max() > 0


def test_heatmaps_edge_points_follow_pyskl_truncation():
    shape = (10, 12)
    points = [(-2.3, 4.0),    # x + 3 sigma = -0.5 truncates to 0: PYSKL still draws column 0
              (-3.0, 4.0),    # x + 3 sigma = -1.2: empty range, nothing drawn
              (12.9, 3.0),    # right of the canvas, partly inside
              (5.0, -1.5),    # above the canvas, partly inside
              (50.0, 50.0),   # far off-canvas
              (11.0, 9.0)]    # last pixel
    kp = np.array(points, np.float32).reshape(len(points), 1, 1, 2)
    score = np.full((len(points), 1, 1), 0.8, np.float32)
    for i in range(len(points)):
        got = gaussian_heatmaps(kp[i:i + 1], score[i:i + 1], shape)
        want = reference_joint_heatmaps(kp[i:i + 1], score[i:i + 1], shape)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    assert gaussian_heatmaps(kp[:1], score[:1], shape)[0, 0, 4, 0] > 0
    assert not gaussian_heatmaps(kp[1:2], score[1:2], shape).any()
    assert not gaussian_heatmaps(kp[4:5], score[4:5], shape).any()


def test_heatmap_peak_is_score_and_persons_merge_by_max():
    kp = np.array([[[[10.0, 12.0]]], [[[10.0, 12.0]]], [[[20.0, 5.0]]]], np.float32)
    score = np.array([[[1.7]], [[0.4]], [[0.3]]], np.float32)
    out = gaussian_heatmaps(kp, score, (30, 30))
    assert out[0, 0, 12, 10] == pytest.approx(1.7)
    assert out[0, 0, 5, 20] == pytest.approx(0.3)
    assert out[0, 0].max() == pytest.approx(1.7)


def test_heatmaps_below_eps_and_empty_inputs():
    kp = np.full((1, 2, 3, 2), 5.0, np.float32)
    score = np.full((1, 2, 3), 0.99e-3, np.float32)
    assert not gaussian_heatmaps(kp, score, (10, 10)).any()
    empty = gaussian_heatmaps(np.zeros((0, 1, 17, 2)), np.zeros((0, 1, 17)), (8, 9))
    assert empty.shape == (1, 17, 8, 9) and not empty.any()
    with pytest.raises(ValueError):
        gaussian_heatmaps(kp, score, (10, 10), sigma=0)


# --------------------------------------------------------------------------- sampling

def test_sampling_short_clip_loops():
    sampler = UniformSampleFrames(8)
    np.testing.assert_array_equal(sampler.frame_indices(5), [0, 1, 2, 3, 4, 0, 1, 2])
    two = UniformSampleFrames(8, num_clips=2)
    np.testing.assert_array_equal(two.frame_indices(5)[8:], np.arange(2, 10) % 5)
    np.testing.assert_array_equal(UniformSampleFrames(4).frame_indices(1), [0, 0, 0, 0])


def test_sampling_medium_clip_spreads_double_steps():
    inds = UniformSampleFrames(8).frame_indices(12)
    steps = np.diff(inds)
    assert len(inds) == 8 and inds[0] in (0, 1) and inds[-1] <= 11
    assert set(steps) <= {1, 2}
    assert inds[0] + (steps == 2).sum() <= 4  # at most n - clip_len extra steps
    np.testing.assert_array_equal(UniformSampleFrames(8).frame_indices(8), np.arange(8))


def test_sampling_long_clip_takes_one_frame_per_segment():
    inds = UniformSampleFrames(8).frame_indices(100)
    bounds = np.arange(9) * 100 // 8
    assert np.all(inds >= bounds[:-1]) and np.all(inds < bounds[1:])


@pytest.mark.parametrize('clip_len,num_frames,num_clips,want', [
    (8, 12, 1, [0, 1, 3, 5, 7, 8, 9, 10]),
    (8, 100, 1, [9, 18, 30, 45, 55, 71, 77, 91]),
    (8, 5, 2, [0, 1, 2, 3, 4, 0, 1, 2, 2, 3, 4, 0, 1, 2, 3, 4]),
    (16, 40, 3, [1, 3, 5, 8, 11, 12, 16, 18, 20, 22, 26, 27, 30, 34, 36, 38,
                 1, 2, 5, 9, 10, 14, 16, 17, 20, 22, 25, 27, 31, 32, 36, 39,
                 1, 3, 6, 9, 11, 14, 16, 17, 20, 24, 26, 29, 31, 33, 36, 38]),
])
def test_sampling_test_mode_reproduces_pyskl_indices(clip_len, num_frames, num_clips, want):
    # Expected values were produced by PYSKL's own UniformSampleFrames._get_test_clips (seed 255).
    got = UniformSampleFrames(clip_len, num_clips=num_clips).frame_indices(num_frames)
    np.testing.assert_array_equal(got, want)


def test_sampling_test_mode_is_deterministic_and_leaves_global_rng_alone():
    np.random.seed(1)
    before = np.random.get_state()[1].copy()
    first = UniformSampleFrames(16).frame_indices(40)
    again = UniformSampleFrames(16).frame_indices(40)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(np.random.get_state()[1], before)
    other_seed = UniformSampleFrames(16, seed=3).frame_indices(40)
    assert not np.array_equal(first, other_seed)


def test_end_density_moves_the_sampled_frames_toward_the_window_end():
    uniform = UniformSampleFrames(16).frame_indices(37)  # a 1.5 s window at 25 fps
    dense = UniformSampleFrames(16, end_density=1.5).frame_indices(37)
    assert np.all(np.diff(dense) >= 0) and dense.min() >= 0 and dense.max() == 36
    # The newest third of the window gets more of the 16 frames, the oldest fewer.
    assert np.sum(dense >= 25) > np.sum(uniform >= 25) and np.sum(dense < 12) < np.sum(
        uniform < 12)
    # The same mapping of PYSKL's indices: frame u of n -> 1 - (1 - u)^1.5.
    u = (uniform + 0.5) / 37
    np.testing.assert_array_equal(dense, np.floor((1 - (1 - u) ** 1.5) * 37))
    train = UniformSampleFrames(16, test_mode=False, rng=np.random.default_rng(0),
                                end_density=2.0).frame_indices(37)
    assert np.mean(train) > 18
    # A window of fewer frames (1.5 s at 13 fps: 20) is moved the same way, its newest frames
    # sampled twice rather than its oldest: a camera's frame rate must not switch the rule off.
    short, plain = (UniformSampleFrames(16, end_density=d).frame_indices(20) for d in (2.0, 1.0))
    assert np.sum(short >= 14) > np.sum(plain >= 14) and short.max() == 19
    # Clips shorter than clip_len are looped as PYSKL loops them; 1 is PYSKL's everywhere.
    np.testing.assert_array_equal(UniformSampleFrames(16, end_density=2.0).frame_indices(10),
                                  UniformSampleFrames(16).frame_indices(10))
    with pytest.raises(ValueError, match='end_density'):
        UniformSampleFrames(16, end_density=0.5)


def test_sampling_train_mode_uses_the_given_generator():
    draws = [UniformSampleFrames(8, test_mode=False, rng=np.random.default_rng(7))
             .frame_indices(100) for _ in range(2)]
    np.testing.assert_array_equal(*draws)
    sampler = UniformSampleFrames(8, test_mode=False, rng=np.random.default_rng(7))
    many = np.array([sampler.frame_indices(100) for _ in range(5)])
    assert len({tuple(row) for row in many}) > 1
    bounds = np.arange(9) * 100 // 8
    assert np.all(many >= bounds[:-1]) and np.all(many < bounds[1:])
    short = UniformSampleFrames(8, test_mode=False, rng=np.random.default_rng(0))
    assert all(np.all(np.diff(short.frame_indices(5)) % 5 == 1) for _ in range(5))


def test_sampling_gathers_every_per_frame_array():
    clip = make_clip(frames=30, seed=2)
    out = UniformSampleFrames(8)(clip)
    inds = out['frame_inds']
    assert out['total_frames'] == 8
    np.testing.assert_array_equal(out['keypoint'], clip['keypoint'][:, inds])
    np.testing.assert_array_equal(out['keypoint_score'], clip['keypoint_score'][:, inds])
    for key in ('object_xy', 'object_score', 'object_class'):
        np.testing.assert_array_equal(out[key], clip[key][inds])


# --------------------------------------------------------------------------- object selection

def _hands(lw, rw, lw_score=1.0, rw_score=1.0):
    kp = np.zeros((17, 2))
    score = np.full(17, 0.9)
    kp[LEFT_WRIST], kp[RIGHT_WRIST] = lw, rw
    score[LEFT_WRIST], score[RIGHT_WRIST] = lw_score, rw_score
    return kp, score


def test_select_all_keeps_instances_at_or_above_threshold():
    kp, ks = _hands((10, 10), (20, 10))
    clip = one_frame_clip([kp], [ks], [(1, 1), (2, 2), (3, 3)], [0.05, 0.1, 0.5], [0, 1, 1])
    out = SelectObjects('all')(clip)
    np.testing.assert_allclose(out['object_score'][0], [0.0, 0.1, 0.5])
    np.testing.assert_array_equal(out['object_class'][0], [-1, 1, 1])
    np.testing.assert_array_equal(clip['object_class'][0], [0, 1, 1])


def test_most_relevant_picks_instance_nearest_both_wrists():
    kp, ks = _hands((10, 10), (20, 10))
    xy = [(15, 12), (80, 80), (14, 10), (200, 200), (11, 11)]
    score = [0.3, 0.9, 0.05, 0.6, 0.8]
    cls = [1, 1, 1, 2, 3]
    out = SelectObjects('most_relevant')(one_frame_clip([kp], [ks], xy, score, cls))
    # class 1: the near one wins over the confident far one; the nearer one is below threshold
    np.testing.assert_array_equal(out['object_class'][0], [1, -1, -1, 2, 3])
    np.testing.assert_allclose(out['object_score'][0], [0.3, 0, 0, 0.6, 0.8])


def test_most_relevant_distance_is_summed_over_both_wrists():
    # A is next to the left wrist only (10 px), B 58 px from each: B has the smaller sum.
    kp, ks = _hands((0, 100), (100, 100))
    xy = [(-10, 100), (50, 130)]
    out = SelectObjects('most_relevant')(one_frame_clip([kp], [ks], xy, [0.5, 0.5], [4, 4]))
    np.testing.assert_array_equal(out['object_class'][0], [-1, 4])


def test_most_relevant_uses_nearest_person_with_valid_wrists():
    near_bad, ks_bad = _hands((300, 300), (302, 300), rw_score=0.0)   # wrists not valid
    far_ok, ks_ok = _hands((10, 10), (12, 10))
    other_ok, ks_other = _hands((100, 100), (102, 100))
    xy = [(301, 301), (60, 60), (101, 101)]
    clip = one_frame_clip([near_bad, far_ok, other_ok], [ks_bad, ks_ok, ks_other],
                          xy, [0.9, 0.5, 0.4], [0, 0, 0])
    out = SelectObjects('most_relevant')(clip)
    # instance 2 is next to person 2's hands; instance 0 only to the person without valid wrists
    np.testing.assert_array_equal(out['object_class'][0], [-1, -1, 0])


def test_most_relevant_without_hands_keeps_the_most_confident():
    kp, ks = _hands((10, 10), (20, 10), lw_score=0.0)
    xy = [(15, 10), (300, 300), (310, 300)]
    out = SelectObjects('most_relevant')(one_frame_clip([kp], [ks], xy, [0.3, 0.9, 0.2],
                                                        [5, 5, 6]))
    np.testing.assert_array_equal(out['object_class'][0], [-1, 5, 6])
    no_persons = one_frame_clip(np.zeros((0, 17, 2)), np.zeros((0, 17)), xy,
                                [0.3, 0.9, 0.2], [5, 5, 6])
    out = SelectObjects('most_relevant')(no_persons)
    np.testing.assert_array_equal(out['object_class'][0], [-1, 5, 6])


def test_most_relevant_decides_per_frame():
    kp0, ks0 = _hands((10, 10), (12, 10))
    kp1, ks1 = _hands((200, 200), (202, 200))
    clip = {
        'keypoint': np.array([[kp0, kp1]], np.float32),
        'keypoint_score': np.array([[ks0, ks1]], np.float32),
        'object_xy': np.array([[(11, 11), (201, 201)]] * 2, np.float32),
        'object_score': np.full((2, 2), 0.5, np.float32),
        'object_class': np.zeros((2, 2), np.int64),
        'img_shape': (480, 640), 'total_frames': 2,
    }
    out = SelectObjects('most_relevant')(clip)
    np.testing.assert_array_equal(out['object_class'], [[0, -1], [-1, 0]])


# --------------------------------------------------------------------------- geometry

def _box_clip():
    kp = np.zeros((1, 1, 17, 2), np.float32)
    score = np.zeros((1, 1, 17), np.float32)
    kp[0, 0, 0], score[0, 0, 0] = (100, 200), 0.9
    kp[0, 0, 1], score[0, 0, 1] = (140, 260), 0.8
    kp[0, 0, 2], score[0, 0, 2] = (0, 0), 1.0        # placeholder zero: ignored
    kp[0, 0, 3], score[0, 0, 3] = (600, 450), 0.0    # missing joint: ignored
    return {
        'keypoint': kp, 'keypoint_score': score,
        'object_xy': np.array([[(300, 250)]], np.float32),
        'object_score': np.array([[0.7]], np.float32),
        'object_class': np.array([[2]], np.int64),
        'img_shape': (480, 640), 'total_frames': 1,
    }


def test_pose_compact_square_box_with_padding():
    clip = _box_clip()
    out = PoseCompact()(clip)
    # tight box x 100..140, y 200..260; half sizes 25 x 37.5, squared to 37.5
    assert out['img_shape'] == (75, 75)
    assert out['crop_box'] == (82, 192, 157, 267)
    np.testing.assert_allclose(out['keypoint'][0, 0, :2], [(18, 8), (58, 68)])
    np.testing.assert_allclose(out['object_xy'][0, 0], (218, 58))
    np.testing.assert_allclose(clip['keypoint'][0, 0, 0], (100, 200))


def test_pose_compact_without_hw_ratio_and_without_image_padding():
    out = PoseCompact(hw_ratio=None)(_box_clip())
    assert out['crop_box'] == (95, 192, 145, 267) and out['img_shape'] == (75, 50)
    clip = _box_clip()
    clip['keypoint'][0, 0, :2, 0] -= 98                     # box would start at x = -15.5
    padded = PoseCompact()(clip)
    assert padded['crop_box'] == (-15, 192, 59, 267)        # int() truncates toward zero
    np.testing.assert_allclose(padded['keypoint'][0, 0, 0], (17, 8))
    clipped = PoseCompact(allow_imgpad=False)(clip)
    assert clipped['crop_box'] == (0, 192, 59, 267)


def test_pose_compact_threshold_leaves_small_clips_alone():
    clip = _box_clip()
    clip['keypoint'][0, 0, 1] = (105, 290)                  # 5 px wide
    out = PoseCompact()(clip)
    assert out['img_shape'] == (480, 640) and 'crop_box' not in out
    np.testing.assert_array_equal(out['keypoint'], clip['keypoint'])


def test_pose_compact_objects_only_clip_is_boxed_around_objects():
    clip = _box_clip()
    clip['keypoint_score'][:] = 0
    clip['object_xy'] = np.array([[(300, 250), (340, 290), (5, 5)]], np.float32)
    clip['object_score'] = np.array([[0.7, 0.4, 0.0]], np.float32)
    clip['object_class'] = np.array([[2, 3, -1]], np.int64)
    out = PoseCompact()(clip)
    assert out['crop_box'] == (295, 245, 345, 295)
    no_box = PoseCompact()({**clip, 'object_score': np.zeros((1, 3), np.float32)})
    assert no_box['img_shape'] == (480, 640)


def test_resize_scales_skeletons_and_objects():
    clip = _box_clip()
    clip['img_shape'] = (100, 200)
    out = Resize((50, 50))(clip)
    assert out['img_shape'] == (50, 50)
    np.testing.assert_allclose(out['keypoint'][0, 0, 0], (25, 100))
    np.testing.assert_allclose(out['object_xy'][0, 0], (75, 125))


def test_flip_mirrors_points_and_swaps_left_right():
    clip = _box_clip()
    clip['keypoint'][0, 0, LEFT_WRIST] = (30, 40)
    clip['keypoint_score'][0, 0, LEFT_WRIST] = 0.55
    out = Flip(flip_ratio=1.0)(clip)
    assert out['flip']
    np.testing.assert_allclose(out['keypoint'][0, 0, RIGHT_WRIST], (610, 40))
    assert out['keypoint_score'][0, 0, RIGHT_WRIST] == pytest.approx(0.55)
    assert out['keypoint_score'][0, 0, LEFT_WRIST] == 0
    np.testing.assert_allclose(out['keypoint'][0, 0, 0], (540, 200))   # nose stays joint 0
    np.testing.assert_allclose(out['object_xy'][0, 0], (340, 250))
    np.testing.assert_array_equal(out['object_class'], clip['object_class'])
    same = Flip(flip_ratio=0.0)(clip)
    assert not same['flip']
    np.testing.assert_array_equal(same['keypoint'], clip['keypoint'])


def test_random_resized_crop_box_and_shift():
    crop = RandomResizedCrop(rng=np.random.default_rng(3))
    for _ in range(20):
        x0, y0, x1, y1 = crop.crop_box((64, 64))
        assert 0 <= x0 < x1 <= 64 and 0 <= y0 < y1 <= 64
        assert 0.5 <= (x1 - x0) * (y1 - y0) / 64 ** 2 <= 1.0
    clip = _box_clip()
    clip['img_shape'] = (64, 64)
    out = RandomResizedCrop(rng=np.random.default_rng(5))(clip)
    x0, y0, _, _ = RandomResizedCrop(rng=np.random.default_rng(5)).crop_box((64, 64))
    np.testing.assert_allclose(out['keypoint'][0, 0, 0], (100 - x0, 200 - y0))
    np.testing.assert_allclose(out['object_xy'][0, 0], (300 - x0, 250 - y0))
    fallback = RandomResizedCrop(aspect_ratio_range=(20.0, 30.0), rng=np.random.default_rng(0))
    assert fallback.crop_box((40, 60)) == (10, 0, 50, 40)


# --------------------------------------------------------------------------- heatmap volumes

def test_generate_heatmaps_channel_layout_per_modality():
    clip = make_clip(frames=3, objects=5, img_shape=(20, 24), seed=4)
    clip['object_class'][0, :2] = 6                  # two instances of one class
    clip['object_class'][1, 0] = -1                  # padding
    both = GenerateHeatmaps()(clip)['imgs']
    skel = GenerateHeatmaps(modality='skeleton')(clip)['imgs']
    objs = GenerateHeatmaps(modality='objects')(clip)['imgs']
    assert both.shape == (24, 3, 20, 24) and both.dtype == np.float32
    assert skel.shape == (17, 3, 20, 24) and objs.shape == (7, 3, 20, 24)
    np.testing.assert_array_equal(both[:17], skel)
    np.testing.assert_array_equal(both[17:], objs)
    want = gaussian_heatmaps(clip['keypoint'], clip['keypoint_score'], (20, 24))
    np.testing.assert_allclose(skel, want.transpose(1, 0, 2, 3), atol=1e-6)


def test_object_channels_equal_one_joint_per_class_route():
    clip = make_clip(frames=4, objects=6, img_shape=(30, 30), seed=5)
    clip['object_class'][:, :3] = 2
    clip['object_class'][2, 4] = -1
    xy, score, cls = clip['object_xy'], clip['object_score'], clip['object_class']
    frames, k = score.shape
    kp = np.broadcast_to(xy.transpose(1, 0, 2)[:, :, None, :], (k, frames, 7, 2))
    per_class = np.where(cls.T[:, :, None] == np.arange(7), score.T[:, :, None], 0.0)
    want = reference_joint_heatmaps(kp, per_class, (30, 30)).transpose(1, 0, 2, 3)
    got = GenerateHeatmaps(modality='objects')(clip)['imgs']
    np.testing.assert_allclose(got, want, atol=1e-6)
    t, j = np.nonzero(cls == 2)
    assert (got[2].max(axis=(1, 2)) > 0).sum() == len(set(t))


def test_instance_peak_is_its_confidence_in_its_class_channel():
    clip = one_frame_clip(np.zeros((0, 17, 2)), np.zeros((0, 17)), [(5, 6), (15, 3)],
                          [0.6, 0.25], [3, 3], img_shape=(20, 20))
    imgs = GenerateHeatmaps()(clip)['imgs']
    assert not imgs[:17].any()
    assert imgs[17 + 3, 0, 6, 5] == pytest.approx(0.6)
    assert imgs[17 + 3, 0, 3, 15] == pytest.approx(0.25)
    assert not np.delete(imgs[17:], 3, axis=0).any()


# --------------------------------------------------------------------------- pipelines

def _snapshot(clip):
    return {k: np.array(v, copy=True) if isinstance(v, np.ndarray) else copy.deepcopy(v)
            for k, v in clip.items()}


def _assert_same(clip, snapshot):
    assert clip.keys() == snapshot.keys()
    for key, value in snapshot.items():
        np.testing.assert_array_equal(clip[key], value)


def test_test_pipeline_is_deterministic_and_does_not_mutate_input():
    clip = make_clip(frames=60, objects=8, seed=6)
    snapshot = _snapshot(clip)
    pipeline = build_pipeline(48, 56, object_mode='most_relevant')
    first = pipeline(clip)['imgs']
    second = build_pipeline(48, 56, object_mode='most_relevant')(clip)['imgs']
    assert isinstance(pipeline, Compose)
    assert first.shape == (24, 48, 56, 56) and first.dtype == np.float32
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(first, encode_clip(clip, clip_len=48, heatmap_size=56,
                                                     object_mode='most_relevant'))
    _assert_same(clip, snapshot)
    assert first[:17].max() > 0.1 and first[17:].max() > 0.1


def test_train_pipeline_is_seeded_augmented_and_does_not_mutate_input():
    clip = make_clip(frames=60, objects=8, seed=7)
    snapshot = _snapshot(clip)
    outs = [build_pipeline(16, (32, 40), train=True, rng=np.random.default_rng(11))(clip)
            for _ in range(2)]
    np.testing.assert_array_equal(outs[0]['imgs'], outs[1]['imgs'])
    assert outs[0]['imgs'].shape == (24, 16, 32, 40)
    pipeline = build_pipeline(16, 32, train=True, rng=np.random.default_rng(1))
    draws = [pipeline(clip)['imgs'] for _ in range(3)]
    assert not np.array_equal(draws[0], draws[1]) or not np.array_equal(draws[1], draws[2])
    _assert_same(clip, snapshot)


@pytest.mark.parametrize('modality,channels', [('skeleton', 17), ('objects', 7), ('both', 24)])
def test_pipeline_channels_per_modality(modality, channels):
    imgs = encode_clip(make_clip(frames=10, seed=8), clip_len=8, heatmap_size=16,
                       modality=modality)
    assert imgs.shape == (channels, 8, 16, 16)


@pytest.mark.parametrize('train', [False, True])
@pytest.mark.parametrize('case', ['one_frame', 'no_persons', 'no_objects', 'zero_scores',
                                  'off_canvas'])
def test_edge_cases_do_not_crash(case, train):
    persons = 0 if case == 'no_persons' else 2
    objects = 0 if case == 'no_objects' else 3
    frames = 1 if case == 'one_frame' else 5
    clip = make_clip(persons=persons, frames=frames, objects=objects, seed=9)
    if case == 'zero_scores':
        clip['keypoint_score'][:] = 0
        clip['object_score'][:] = 0
    if case == 'off_canvas':
        clip['keypoint'] = clip['keypoint'] + np.float32(1e4)
        clip['object_xy'] = clip['object_xy'] - np.float32(1e4)
    rng = np.random.default_rng(0)
    imgs = build_pipeline(8, 12, train=train, rng=rng, object_mode='most_relevant')(clip)['imgs']
    assert imgs.shape == (24, 8, 12, 12) and np.isfinite(imgs).all()
    if case in ('no_persons', 'zero_scores'):
        assert not imgs[:17].any()
    if case in ('no_objects', 'zero_scores', 'off_canvas'):
        assert not imgs[17:].any()


@pytest.mark.parametrize('transform', [
    UniformSampleFrames(4), SelectObjects('all'), SelectObjects('most_relevant'), PoseCompact(),
    Resize(32), RandomResizedCrop(rng=np.random.default_rng(0)), Flip(flip_ratio=1.0),
    GenerateHeatmaps()], ids=lambda t: type(t).__name__)
def test_each_transform_leaves_its_input_untouched(transform):
    clip = make_clip(frames=6, objects=4, seed=10)
    clip['img_shape'] = (64, 80)
    snapshot = _snapshot(clip)
    out = transform(clip)
    _assert_same(clip, snapshot)
    assert out is not clip
