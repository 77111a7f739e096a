"""Tests of nearest-stamp pairing of skeleton frames with object messages."""

import numpy as np
import pytest

from skobj_ros.core.sync import Synchronizer
from skobj_ros.messages.frames import Objects, Skeletons


def objs(stamp, received=0.0, tag=0):
    return Objects(stamp=stamp, scores=np.array([tag], np.float32), received=received)


def tags(frames):
    return [None if f.objects is None else float(f.objects.scores[0]) for f in frames]


def skel(*stamps):
    return [Skeletons(stamp=t) for t in stamps]


def test_nearest_within_slop():
    sync = Synchronizer(slop=0.05)
    for i, t in enumerate([1.0, 1.1, 1.2]):
        sync.add_objects(objs(t, tag=i))
    frames = sync.pair(skel(0.96, 1.04, 1.07, 1.19, 1.3, 2.0))
    assert tags(frames) == [0, 0, 1, 2, None, None]
    assert [f.stamp for f in frames] == [0.96, 1.04, 1.07, 1.19, 1.3, 2.0]


def test_slop_boundary_is_inclusive():
    sync = Synchronizer(slop=0.05)
    sync.add_objects(objs(1712345678.0, tag=1))
    frames = sync.pair(skel(1712345678.05, 1712345677.95, 1712345678.0501))
    assert tags(frames) == [1, 1, None]
    sync = Synchronizer(slop=0.05)
    sync.add_objects(objs(1.0, tag=1))
    assert tags(sync.pair(skel(1.05, 0.95, 1.051))) == [1, 1, None]


def test_tie_goes_to_earlier_stamp():
    sync = Synchronizer(slop=0.2)
    sync.add_objects(objs(1.0, tag=1))
    sync.add_objects(objs(1.5, tag=2))
    sync.add_objects(objs(1.25, tag=3))  # out of order, inserted between
    assert tags(sync.pair(skel(1.125, 1.375, 1.126))) == [1, 3, 3]


def test_no_objects_gives_none():
    sync = Synchronizer()
    assert sync.pair([]) == []
    assert tags(sync.pair(skel(1.0, 2.0))) == [None, None]
    assert sync.last_stamp is None and sync.last_received is None


def test_out_of_order_insertion_keeps_stamps_sorted():
    sync = Synchronizer(slop=0.01)
    stamps = [3.0, 3.2, 3.1, 3.05, 3.3, 3.15]
    for i, t in enumerate(stamps):
        assert sync.add_objects(objs(t, tag=i)) is False
    query = sorted(stamps)
    assert tags(sync.pair(skel(*query))) == [stamps.index(t) for t in query]
    assert len(sync) == 6 and sync.newest_stamp == 3.3


def test_duplicate_stamp_replaces():
    sync = Synchronizer()
    sync.add_objects(objs(1.0, tag=1))
    sync.add_objects(objs(1.0, tag=2))
    assert len(sync) == 1
    assert tags(sync.pair(skel(1.0))) == [2]


def test_backwards_by_more_than_one_second_resets():
    sync = Synchronizer(slop=0.05)
    for t in (10.0, 10.1, 10.2):
        sync.add_objects(objs(t, tag=1))
    assert sync.add_objects(objs(9.3, tag=2)) is False  # 0.9 s back: reorder
    assert len(sync) == 4
    assert sync.add_objects(objs(9.0, tag=3)) is True  # 1.2 s back: new timeline
    assert len(sync) == 1 and sync.newest_stamp == 9.0
    assert tags(sync.pair(skel(9.0, 10.1))) == [3, None]


def test_last_stamp_and_received_follow_arrivals():
    sync = Synchronizer()
    sync.add_objects(objs(5.0, received=100.0))
    sync.add_objects(objs(4.9, received=100.5))
    assert sync.last_stamp == 4.9 and sync.last_received == 100.5
    assert sync.newest_stamp == 5.0
    sync.clear()
    assert len(sync) == 0 and sync.last_stamp is None and sync.last_received is None
    assert tags(sync.pair(skel(5.0))) == [None]


def test_buffer_drops_old_messages_and_is_bounded():
    sync = Synchronizer(slop=0.05, buffer_sec=1.0, max_messages=2048)
    for i in range(31):
        sync.add_objects(objs(i * 0.1, tag=i))
    assert sync.newest_stamp == pytest.approx(3.0)
    assert len(sync) in (10, 11)  # stamps in [2.0, 3.0] up to float rounding
    assert tags(sync.pair(skel(1.0, 2.5))) == [None, 25]

    sync = Synchronizer(buffer_sec=100.0, max_messages=8)
    for i in range(50):
        sync.add_objects(objs(i * 0.01, tag=i))
    assert len(sync) == 8
    assert tags(sync.pair(skel(0.42, 0.49))) == [42, 49]
    assert tags(sync.pair(skel(0.41)))[0] == 42  # 0.41 itself was evicted; 0.42 is in slop


def test_pairs_a_full_window_vectorized():
    rng = np.random.default_rng(0)
    sync = Synchronizer(slop=0.02)
    obj_t = np.sort(rng.uniform(0, 5, 100))
    for i, t in enumerate(obj_t):
        sync.add_objects(objs(float(t), tag=i))
    sk_t = np.sort(rng.uniform(0, 5, 150))
    got = tags(sync.pair(skel(*sk_t.tolist())))
    for t, g in zip(sk_t, got):
        d = np.abs(obj_t - t)
        best = int(np.argmin(d))  # argmin takes the first (earlier) on ties
        assert g == (best if d[best] <= 0.02 else None)


def test_rejects_bad_parameters():
    with pytest.raises(ValueError):
        Synchronizer(slop=-1)
    with pytest.raises(ValueError):
        Synchronizer(max_messages=0)


def test_pair_until_ignores_objects_stamped_after_the_tick():
    sync = Synchronizer(slop=0.05)
    sync.add_objects(Objects(stamp=1.00))
    sync.add_objects(Objects(stamp=1.03))
    frame = Skeletons(stamp=1.02)
    assert sync.pair([frame])[0].objects.stamp == 1.03
    assert sync.pair([frame], until=1.02)[0].objects.stamp == 1.00
    assert sync.pair([frame], until=0.5)[0].objects is None
