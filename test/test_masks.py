"""Masks -> instances -> centers with real OpenCV on drawn masks (no DDS)."""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from skobj_ros.core.masks import (center_of_mass, find_instances, mask_to_instances,
                                  MaskSettings, ScorePairer)
from skobj_ros.messages.errors import ImageError
from skobj_ros.messages.images import decode_image, decode_scores, image_msg, image_stamp

H, W = 240, 320


def numpy_center(binary):
    """Return the center of mass of a boolean mask the slow, obvious way."""
    ys, xs = np.nonzero(binary)
    return xs.mean(), ys.mean(), len(xs)


def fake(pixels, encoding, step=None, bigendian=False, data=None, stamp=(1, 0)):
    """Return an Image-like object (attributes only, as rosbags gives them)."""
    arr = np.ascontiguousarray(pixels)
    if bigendian:
        arr = arr.astype(arr.dtype.newbyteorder('>'))
    rows = arr.reshape(arr.shape[0], -1).view(np.uint8)
    if step is not None and step > rows.shape[1]:
        rows = np.concatenate([rows, np.full((rows.shape[0], step - rows.shape[1]), 77,
                                             np.uint8)], axis=1)
    return SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=stamp[0], nanosec=stamp[1]),
                               frame_id='cam'),
        height=arr.shape[0], width=arr.shape[1], encoding=encoding, is_bigendian=bigendian,
        step=rows.shape[1] if step is None else step,
        data=rows.tobytes() if data is None else data)


def sorted_xy(found):
    return found.xy[np.lexsort((found.xy[:, 1], found.xy[:, 0]))]


# -- centers --------------------------------------------------------------------------------------
def test_centers_match_numpy_center_of_mass_for_drawn_shapes():
    rng = np.random.default_rng(3)
    for trial in range(20):
        img = np.zeros((H, W), np.uint8)
        truth = []
        for c in range(4):  # one shape per class, kept apart in four quadrants
            cx, cy = 40 + 160 * (c % 2) + rng.uniform(0, 60), 30 + 120 * (c // 2) + rng.uniform(
                0, 40)
            pts = np.array([[cx + rng.uniform(-35, 35), cy + rng.uniform(-25, 25)]
                            for _ in range(6)], np.int32)
            hull = cv2.convexHull(pts)
            cv2.fillPoly(img, [hull], c + 1)
            truth.append(numpy_center(img == c + 1))
        found = find_instances(img, MaskSettings(min_area=1))
        assert len(found) == 4
        for c, (x, y, area) in enumerate(truth):
            i = int(np.flatnonzero(found.class_ids == c)[0])
            assert abs(found.xy[i, 0] - x) < 0.5 and abs(found.xy[i, 1] - y) < 0.5
            assert found.areas[i] == area
        assert found.xy.dtype == np.float64 and found.scores.dtype == np.float32


def test_touching_same_class_parts_are_one_in_a_class_map_and_two_in_an_instance_map():
    cls = np.zeros((H, W), np.uint8)
    cls[50:100, 40:100] = 2  # class_id 1 (leg), two rectangles sharing an edge
    cls[50:100, 100:180] = 2
    cls[150:170, 200:220] = 2  # and a third one touching the second only at a corner...
    cls[130:150, 180:200] = 2  # ...through this one (8-connected diagonally)
    cls[100:130, 160:180] = 2
    one = find_instances(cls, MaskSettings(min_area=1))
    assert len(one) == 1 and one.class_ids.tolist() == [1]
    x, y, area = numpy_center(cls == 2)
    assert abs(one.xy[0, 0] - x) < 1e-6 and abs(one.xy[0, 1] - y) < 1e-6 and one.areas[0] == area

    inst = np.zeros((H, W, 2), np.uint8)
    inst[50:100, 40:100] = (2, 1)
    inst[50:100, 100:180] = (2, 2)
    two = find_instances(inst, MaskSettings(min_area=1))
    assert len(two) == 2
    assert np.allclose(sorted_xy(two), [[69.5, 74.5], [139.5, 74.5]])


def test_class_map_keeps_apart_what_only_4_connectivity_would_join_and_a_part_in_a_hole():
    cls = np.zeros((H, W), np.uint8)
    cv2.circle(cls, (160, 120), 80, 3, thickness=12)  # a ring ...
    cv2.circle(cls, (160, 120), 30, 3, thickness=-1)  # ... with a disk inside its hole
    cls[10:20, 10:60] = 3  # and an L-shaped neighbour whose box overlaps nothing
    found = find_instances(cls, MaskSettings(min_area=1))
    assert len(found) == 3
    n, labels = cv2.connectedComponents((cls == 3).astype(np.uint8), connectivity=8)
    expect = sorted(numpy_center(labels == k)[:2] for k in range(1, n))
    got = sorted(map(tuple, found.xy))
    assert np.allclose(got, expect, atol=1e-6)


def test_instances_of_one_id_split_by_an_occluder_are_one_instance():
    inst = np.zeros((H, W, 2), np.uint16)
    inst[20:60, 20:60] = (5, 300)  # instance id above 255: 16UC2
    inst[20:60, 200:240] = (5, 300)
    inst[100:140, 100:140] = (5, 301)
    found = find_instances(inst, MaskSettings(min_area=1))
    assert len(found) == 2
    big = int(np.argmax(found.areas))
    assert found.areas[big] == 3200 and np.allclose(found.xy[big], [129.5, 39.5])
    assert found.class_ids.tolist() == [4, 4]


def test_min_area_drops_small_instances_and_counts_them():
    cls = np.zeros((H, W), np.uint8)
    cls[10:17, 10:17] = 1  # 49 pixels
    cls[100:110, 100:110] = 1  # 100 pixels
    found = find_instances(cls, MaskSettings(min_area=50))
    assert len(found) == 1 and found.areas.tolist() == [100] and found.dropped == {'small': 1}
    assert len(find_instances(cls, MaskSettings(min_area=49))) == 2


def test_score_image_gives_each_instance_the_mean_of_its_pixels():
    cls = np.zeros((H, W), np.uint8)
    scores = np.zeros((H, W), np.float32)
    cls[10:30, 10:30] = 1
    scores[10:30, 10:20], scores[10:30, 20:30] = 0.9, 0.5  # mean 0.7
    cls[100:120, 100:140] = 2
    scores[100:120, 100:140] = 0.25
    found = find_instances(cls, MaskSettings(), scores)
    assert np.allclose(sorted(found.scores), [0.25, 0.7], atol=1e-6)
    assert found.scores[0] == pytest.approx(0.7, abs=1e-6)  # highest score first
    plain = find_instances(cls, MaskSettings(default_score=0.6))
    assert np.allclose(plain.scores, 0.6)
    # the same through the interleaved-cluster path (a part inside a ring of its class)
    ring = np.zeros((H, W), np.uint8)
    cv2.circle(ring, (160, 120), 80, 1, thickness=10)
    ring[110:130, 150:170] = 1
    sc = np.where(ring > 0, 0.4, 0.0).astype(np.float32)
    sc[110:130, 150:170] = 0.8
    found = find_instances(ring, MaskSettings(), sc)
    assert np.allclose(sorted(found.scores), [0.4, 0.8], atol=1e-6)


def test_score_image_of_another_size_is_an_error():
    with pytest.raises(ImageError) as err:
        find_instances(np.zeros((H, W), np.uint8), MaskSettings(),
                       np.zeros((H, W + 1), np.float32))
    assert err.value.reason == 'size'


def test_classes_outside_the_configured_ones_and_filtered_classes_are_dropped():
    cls = np.zeros((H, W), np.uint8)
    cls[10:30, 10:30] = 1
    cls[50:70, 50:70] = 3
    cls[100:120, 100:120] = 9  # class_id 8: not one of 7
    found = find_instances(cls, MaskSettings(num_classes=7))
    assert sorted(found.class_ids.tolist()) == [0, 2]
    assert found.dropped == {'unknown_class_pixels': 400}
    only = find_instances(cls, MaskSettings(keep_classes=(2,)))
    assert only.class_ids.tolist() == [2]
    assert only.dropped['filtered_class_pixels'] == 400


def test_output_size_scales_centers_from_a_downscaled_mask():
    cls = np.zeros((H, W), np.uint8)
    cls[10:20, 30:50] = 1  # center (39.5, 14.5)
    found = find_instances(cls, MaskSettings(output_size=(2 * W, 2 * H)))
    assert np.allclose(found.xy, [[(39.5 + 0.5) * 2 - 0.5, (14.5 + 0.5) * 2 - 0.5]])
    # the full-size mask of the same scene gives the same center
    big = cv2.resize(cls, (2 * W, 2 * H), interpolation=cv2.INTER_NEAREST)
    assert np.allclose(find_instances(big, MaskSettings()).xy, found.xy)


def test_max_objects_keeps_the_best():
    cls = np.zeros((H, W), np.uint8)
    for i in range(6):
        cls[10:20 + 2 * i, 10 + 40 * i:30 + 40 * i] = 1
    found = find_instances(cls, MaskSettings(min_area=1, max_objects=2))
    assert len(found) == 2 and found.dropped['too_many'] == 4
    assert found.areas.tolist() == [400, 360]


def test_many_noise_blobs_take_the_single_labelling_path():
    rng = np.random.default_rng(0)
    cls = (rng.random((H, W)) < 0.02).astype(np.uint8)  # salt: hundreds of 1-pixel blobs
    cls[100:140, 100:140] = 1
    found = find_instances(cls, MaskSettings(min_area=50))
    assert len(found) == 1 and found.dropped['small'] > 100


def test_empty_mask_gives_no_instances():
    for pixels in (np.zeros((H, W), np.uint8), np.zeros((H, W, 2), np.uint16)):
        found = find_instances(pixels, MaskSettings())
        assert len(found) == 0 and found.xy.shape == (0, 2)


def test_center_of_mass_of_a_binary_mask_and_a_crop():
    mask = np.zeros((50, 60), bool)
    mask[10:20, 5:25] = True
    assert center_of_mass(mask) == pytest.approx((14.5, 14.5, 200.0))
    assert center_of_mass(mask, origin=(100, 200))[:2] == pytest.approx((114.5, 214.5))
    assert center_of_mass(np.zeros((4, 4), np.uint8)) is None


# -- decoding and bad images ----------------------------------------------------------------------
def test_decode_every_encoding_padding_and_big_endian():
    rng = np.random.default_rng(1)
    cases = {'mono8': np.uint8, '8UC1': np.uint8, 'mono16': np.uint16, '16UC1': np.uint16}
    for enc, dt in cases.items():
        px = rng.integers(0, 8, (7, 5)).astype(dt)
        assert np.array_equal(decode_image(fake(px, enc)), px)
        assert np.array_equal(decode_image(fake(px, enc, step=px.strides[0] + 3)), px)
        assert np.array_equal(decode_image(fake(px, enc, bigendian=True)), px)
    for enc, dt in (('8UC2', np.uint8), ('16UC2', np.uint16)):
        px = rng.integers(0, 300, (7, 5, 2)).astype(dt)
        out = decode_image(fake(px, enc, bigendian=True, step=px.strides[0] + 2))
        assert out.shape == (7, 5, 2) and np.array_equal(out, px)
        assert out.dtype.isnative
    # a real rclpy message, round trip
    px = rng.integers(0, 8, (7, 5, 2)).astype(np.uint16)
    assert np.array_equal(decode_image(image_msg(px, '16UC2', 3.5)), px)


def test_big_endian_16bit_class_map_gives_the_same_instances():
    cls = np.zeros((H, W), np.uint16)
    cls[10:40, 10:60] = 4
    little = mask_to_instances(fake(cls, '16UC1'), MaskSettings())
    big = mask_to_instances(fake(cls, '16UC1', bigendian=True), MaskSettings())
    assert len(big) == 1 and np.allclose(big.xy, little.xy)


@pytest.mark.parametrize('case, reason, field', [
    ('encoding', 'encoding', 'encoding'),
    ('rgb8', 'encoding', 'encoding'),
    ('zero_width', 'size', 'width'),
    ('zero_height', 'size', 'height'),
    ('step_small', 'step', 'step'),
    ('truncated', 'truncated', 'data'),
    ('longer', 'layout', 'data'),
    ('not_bytes', 'layout', 'data'),
    ('stamp', 'stamp', 'header.stamp.nanosec'),
])
def test_bad_images_are_rejected_with_field_and_reason(case, reason, field):
    px = np.zeros((6, 8), np.uint16)
    msg = fake(px, '16UC1')
    if case == 'encoding':
        msg.encoding = 'weird'
    elif case == 'rgb8':
        msg.encoding = 'rgb8'
    elif case == 'zero_width':
        msg.width = 0
    elif case == 'zero_height':
        msg.height = 0
    elif case == 'step_small':
        msg.step = 15  # < 8 x 2
    elif case == 'truncated':
        msg.data = msg.data[:-1]
    elif case == 'longer':
        msg.data = msg.data + b'\0'
    elif case == 'not_bytes':
        msg.data = 12345
    elif case == 'stamp':
        msg.header.stamp.nanosec = 2_000_000_000
    with pytest.raises(ImageError) as err:
        image_stamp(msg)
        decode_image(msg)
    assert err.value.reason == reason and err.value.field == field
    assert field in str(err.value)


@pytest.mark.parametrize('value, reason', [(np.nan, 'not_finite'), (np.inf, 'not_finite'),
                                           (1.5, 'score_range'), (-0.1, 'score_range')])
def test_bad_score_images(value, reason):
    sc = np.full((6, 8), 0.5, np.float32)
    sc[2, 3] = value
    with pytest.raises(ImageError) as err:
        decode_scores(fake(sc, '32FC1'))
    assert err.value.reason == reason and 'x=3, y=2' in str(err.value)
    with pytest.raises(ImageError) as err:
        decode_scores(fake(np.zeros((6, 8), np.uint8), 'mono8'))
    assert err.value.reason == 'encoding'
    ok = decode_scores(fake(np.full((6, 8), 1.0, np.float32), '32FC1', bigendian=True))
    assert np.all(ok == 1.0)


def test_image_msg_checks_channels():
    with pytest.raises(ValueError):
        image_msg(np.zeros((4, 4), np.uint8), '8UC2', 0.0)
    with pytest.raises(ValueError):
        image_msg(np.zeros((4, 4), np.uint8), 'bgr8', 0.0)
    with pytest.raises(ValueError):
        image_msg(np.zeros((4, 4, 3), np.uint8), 'rgb8', 0.0)
    msg = image_msg(np.zeros((4, 5, 3), np.uint8), 'bgr8', 0.0)
    assert (msg.width, msg.height, msg.step, len(msg.data)) == (5, 4, 15, 60)


# -- pairing --------------------------------------------------------------------------------------
def test_score_pairer_pairs_by_exact_stamp_in_either_order_and_times_out():
    p = ScorePairer(timeout_sec=0.2, size=3)
    assert p.add_mask((1, 0), 'm1', now=0.0) == []
    assert p.add_scores((1, 0), 's1', now=0.01) == [('m1', 's1')]
    assert p.add_scores((2, 0), 's2', now=0.02) == []
    assert p.add_mask((2, 0), 'm2', now=0.03) == [('m2', 's2')]
    assert p.add_mask((3, 0), 'm3', now=0.1) == []
    assert p.add_scores((3, 1), 'other', now=0.1) == []  # not the exact stamp
    assert p.expire(now=0.2) == []
    assert p.expire(now=0.35) == [('m3', None)]
    assert p.unpaired == {'no_scores': 1, 'no_mask': 1}
    assert p.add_mask((4, 0), 'm4', now=1.0, wait=False) == [('m4', None)]
    # a full buffer sends the oldest mask on with no scores
    for i in range(3):
        p.add_mask((10 + i, 0), f'w{i}', now=2.0 + i)
    assert p.add_mask((20, 0), 'w3', now=6.0) == [('w0', None)]
    assert p.waiting() == 3
