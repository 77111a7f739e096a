"""The ROS-free recognition core: windows, freshness, the sim-time cut, results."""

import math

import numpy as np
import pytest
from skobj_ros.backends import make_backend
from skobj_ros.core.recognizer import Recognizer, RecognizerConfig
from skobj_ros.messages.frames import Objects, Skeletons
from skobj_ros.networks.checkpoint import load_checkpoint


@pytest.fixture
def core(small_checkpoint):
    model, meta, cid = load_checkpoint(str(small_checkpoint))
    return Recognizer(make_backend('eager', model), meta, cid,
                      RecognizerConfig(window_sec=1.0, min_frames=3))


def frame(t, rng, received=0.0):
    kp = rng.uniform(500, 700, (1, 17, 2)).astype(np.float32)
    return Skeletons(stamp=t, keypoints=kp, scores=np.full((1, 17), 0.9, np.float32),
                     persons=np.zeros(1, np.int64), received=received)


def objects(t):
    return Objects(stamp=t, xy=np.array([[600, 600]], np.float32),
                   scores=np.array([0.8], np.float32), class_ids=np.array([1]))


def test_result_schema_and_freshness(core):
    rng = np.random.default_rng(0)
    assert core.snapshot() == (None, 'no_fresh_skeletons')
    core.add_skeletons(frame(10.0, rng))
    assert core.snapshot() == (None, 'too_few_frames')
    for i in range(1, 40):
        core.add_skeletons(frame(10.0 + i / 30, rng, received=float(i)))
        core.add_objects(objects(10.0 + i / 30))
    snap, why = core.snapshot()
    assert why is None and snap.frames == 31  # 1.0 s at 30 fps, both ends inclusive
    assert math.isclose(snap.stamp, 10.0 + 39 / 30) and snap.newest_received == 39.0
    assert snap.object_frames == 31
    result = core.run(snap)
    assert math.isclose(sum(result['scores'].values()), 1.0, abs_tol=1e-9)
    assert result['label'] == max(result['scores'], key=result['scores'].get)
    # Nothing new since: the next tick publishes nothing (no stale labels).
    assert core.snapshot() == (None, 'no_fresh_skeletons')


def test_sim_time_cut_holds_back_future_frames(core):
    rng = np.random.default_rng(0)
    for i in range(40):  # frames up to 1.3 s arrive before the 1.0 s tick runs
        core.add_skeletons(frame(i / 30, rng))
    snap, _ = core.snapshot(now=1.0)
    assert math.isclose(snap.stamp, 1.0) and snap.frames == 31
    assert math.isclose(snap.window_start, 0.0, abs_tol=1e-9)
    snap2, _ = core.snapshot(now=1.2)
    assert math.isclose(snap2.stamp, 1.2) and snap2.frames == 31


def test_backwards_stamps_reset_and_recognition_resumes(core):
    rng = np.random.default_rng(0)
    for i in range(30):
        core.add_skeletons(frame(100 + i / 30, rng))
    assert core.snapshot()[0] is not None
    assert core.add_skeletons(frame(5.0, rng)) == 'backwards'
    for i in range(1, 10):
        core.add_skeletons(frame(5.0 + i / 30, rng))
    # a reset starts a new window: no label until it is 90 % full (min_window_fill)
    assert core.snapshot() == (None, 'window_filling')
    for i in range(10, 28):
        core.add_skeletons(frame(5.0 + i / 30, rng))
    snap, why = core.snapshot()
    assert why is None and snap.window_start == 5.0 and snap.frames == 28


def test_first_window_waits_until_nearly_full(core):
    rng = np.random.default_rng(0)
    for i in range(20):  # 0.63 s of a 1.0 s window
        core.add_skeletons(frame(i / 30, rng))
    assert core.snapshot() == (None, 'window_filling')
    core.reconfigure(min_window_fill=0.5)
    snap, why = core.snapshot()
    assert why is None and snap.frames == 20 and snap.window_start == 0.0
    # stamps denser than the window can hold (max_frames): it is as full as it gets
    core.reconfigure(min_window_fill=0.9)
    for i in range(1000):
        core.add_skeletons(frame(10.0 + i / 1000, rng))
    snap, why = core.snapshot()
    assert why is None and snap.frames == core.window.max_frames


def test_reconfigure_rejects_bad_values_and_keeps_old(core):
    before = core.config.stride_sec
    with pytest.raises(ValueError, match='stride_sec'):
        core.reconfigure(stride_sec=0.0)
    assert core.config.stride_sec == before > 0
    core.reconfigure(object_mode='most_relevant', window_sec=0.5)
    assert core.object_mode == 'most_relevant' and core.config.window_sec == 0.5


def test_skeleton_timeline_reset_drops_objects_of_the_old_timeline(core):
    rng = np.random.default_rng(0)
    for i in range(10):
        core.add_skeletons(frame(100 + i / 30, rng))
        core.add_objects(objects(100 + i / 30))
    assert core.add_skeletons(frame(5.0, rng)) == 'backwards'
    assert len(core.sync) == 0
