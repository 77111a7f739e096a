"""Tests of the sliding window and of window -> clip conversion."""

import numpy as np
import pytest

from skobj_ros.core.window import frames_to_clip, SlidingWindow
from skobj_ros.messages.frames import Frame, Objects, Skeletons


def sk(stamp, persons=(), received=0.0, v=17):
    persons = np.asarray(persons, np.int64)
    m = persons.size
    # Coordinates encode (person id, joint) so alignment can be checked exactly.
    kp = np.zeros((m, v, 2), np.float32)
    kp[..., 0] = persons[:, None] * 100 + np.arange(v)
    kp[..., 1] = stamp
    scores = np.full((m, v), 0.5, np.float32)
    return Skeletons(stamp=stamp, keypoints=kp, scores=scores, persons=persons,
                     received=received)


def stamps(window):
    return [f.stamp for f in window.frames()]


def test_trims_to_window_sec():
    w = SlidingWindow(window_sec=1.0)
    for i in range(40):
        assert w.push(sk(i * 0.05)) is None
    assert stamps(w)[0] >= w.newest_stamp - 1.0
    assert len(w) in (20, 21)
    assert w.span() <= 1.0 and w.span() == pytest.approx(1.0, abs=0.051)
    assert stamps(w) == sorted(stamps(w))


def test_shortening_window_sec_trims_at_once():
    w = SlidingWindow(window_sec=2.0)
    for i in range(21):
        w.push(sk(i * 0.1))
    w.window_sec = 0.5
    assert w.frames()[0].stamp >= 1.5 - 1e-9 and len(w) in (5, 6)
    with pytest.raises(ValueError):
        w.window_sec = 0


def test_backwards_reset():
    w = SlidingWindow(window_sec=2.0, reset_backwards_sec=1.0)
    for t in (10.0, 10.5, 11.0):
        w.push(sk(t))
    assert w.push(sk(10.2)) is None  # 0.8 s back: reordered in place
    assert stamps(w) == [10.0, 10.2, 10.5, 11.0]
    assert w.push(sk(9.9)) == 'backwards'
    assert stamps(w) == [9.9]


def test_small_reorder_and_duplicate_stamp():
    w = SlidingWindow()
    w.push(sk(1.0, persons=[1]))
    w.push(sk(1.2, persons=[1]))
    w.push(sk(1.1, persons=[1]))
    assert stamps(w) == [1.0, 1.1, 1.2]
    w.push(sk(1.1, persons=[7]))
    assert stamps(w) == [1.0, 1.1, 1.2]
    assert w.frames()[1].persons.tolist() == [7]


def test_gap_longer_than_window_empties_it():
    w = SlidingWindow(window_sec=2.0)
    for t in (0.0, 0.5, 1.0):
        w.push(sk(t))
    assert w.push(sk(2.9)) is None  # still within 2 s of some frames
    assert stamps(w) == [1.0, 2.9]
    assert w.push(sk(5.5)) == 'gap'
    assert stamps(w) == [5.5] and w.span() == 0.0


def test_bounds_and_bookkeeping():
    w = SlidingWindow(window_sec=100.0, max_frames=5)
    for i in range(12):
        w.push(sk(float(i), received=1000.0 + i))
    assert stamps(w) == [7.0, 8.0, 9.0, 10.0, 11.0]
    assert w.newest_stamp == 11.0 and w.newest_received == 1011.0
    w.push(sk(10.5, received=2000.0))
    assert w.newest_stamp == 11.0 and w.newest_received == 2000.0
    w.clear()
    assert len(w) == 0 and w.newest_stamp is None and w.newest_received is None
    assert w.span() == 0.0


def test_frames_to_clip_aligns_persons_by_id():
    objects = Objects(stamp=0.0, xy=np.array([[1, 2], [3, 4], [5, 6]], np.float32),
                      scores=np.array([0.9, 0.8, 0.7], np.float32),
                      class_ids=np.array([0, 3, 6]))
    frames = [
        Frame(sk(0.0, persons=[5, 2]), objects),
        Frame(sk(0.1, persons=[9]), None),
        Frame(sk(0.2, persons=[]), Objects(stamp=0.2)),
        Frame(sk(0.3, persons=[2, 9]),
              Objects(stamp=0.3, xy=np.array([[7, 8]], np.float32),
                      scores=np.array([0.5], np.float32), class_ids=np.array([1]))),
    ]
    clip = frames_to_clip(frames, img_shape=(480, 640))
    assert clip['keypoint'].shape == (3, 4, 17, 2) and clip['keypoint'].dtype == np.float32
    assert clip['keypoint_score'].shape == (3, 4, 17)
    assert clip['total_frames'] == 4 and clip['img_shape'] == (480, 640)
    present = clip['keypoint_score'][:, :, 0] > 0
    # rows: ids 2, 5, 9
    assert present.tolist() == [[True, False, False, True],
                                [True, False, False, False],
                                [False, True, False, True]]
    for row, pid in enumerate([2, 5, 9]):
        for t in np.flatnonzero(present[row]):
            np.testing.assert_array_equal(clip['keypoint'][row, t, :, 0],
                                          pid * 100 + np.arange(17))
            assert np.all(clip['keypoint'][row, t, :, 1] == pytest.approx(0.1 * t))
    assert np.all(clip['keypoint'][~present] == 0)
    assert clip['object_xy'].shape == (4, 3, 2) and clip['object_xy'].dtype == np.float32
    assert clip['object_class'].dtype == np.int64
    assert clip['object_class'].tolist() == [[0, 3, 6], [-1, -1, -1], [-1, -1, -1],
                                             [1, -1, -1]]
    np.testing.assert_allclose(clip['object_score'],
                               [[0.9, 0.8, 0.7], [0, 0, 0], [0, 0, 0], [0.5, 0, 0]])
    np.testing.assert_array_equal(clip['object_xy'][3], [[7, 8], [0, 0], [0, 0]])


def test_frames_to_clip_caps_persons_by_presence():
    frames = [sk(t * 0.1, persons=ids) for t, ids in enumerate(
        [[1, 2, 3], [1, 3, 4], [1, 3], [4, 5]])]
    clip = frames_to_clip(frames, max_persons=2)  # presence: 1:3, 3:3, 4:2, 2:1, 5:1
    assert clip['keypoint'].shape[0] == 2
    np.testing.assert_array_equal(clip['keypoint'][:, 0, 0, 0], [100, 300])
    clip = frames_to_clip(frames, max_persons=3)  # 4 beats 2 and 5
    np.testing.assert_array_equal(clip['keypoint'][2, 1, 0, 0], 400)
    assert (clip['keypoint_score'][:, 3, 0] > 0).tolist() == [False, False, True]


def test_frames_to_clip_empty_inputs():
    clip = frames_to_clip([Frame(sk(0.0)), Frame(sk(0.1))])
    assert clip['keypoint'].shape == (0, 2, 17, 2)
    assert clip['object_xy'].shape == (2, 0, 2) and clip['object_class'].shape == (2, 0)
    clip = frames_to_clip([])
    assert clip['total_frames'] == 0 and clip['keypoint'].shape == (0, 0, 17, 2)


def test_frames_to_clip_checks_joint_count():
    with pytest.raises(ValueError):
        frames_to_clip([sk(0.0, persons=[1], v=13)], num_joints=17)
    clip = frames_to_clip([sk(0.0, persons=[1], v=13)], num_joints=13)
    assert clip['keypoint'].shape == (1, 1, 13, 2)
