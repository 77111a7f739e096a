"""person_selection: the worker rule and IKEA ASM's active rule, and what others in view do."""

import numpy as np
import pytest
from skobj_ros.backends import make_backend
from skobj_ros.core.cameras import run_batch
from skobj_ros.core.params import resolve
from skobj_ros.core.persons import (active_person, active_rows, link_tracks, resolve_selection,
                                    select_persons, select_worker, SelectPersons, worker_rows)
from skobj_ros.core.recognizer import Recognizer, RecognizerConfig
from skobj_ros.core.window import frames_to_clip
from skobj_ros.datasets.synth import generate_stream
from skobj_ros.messages.frames import Objects, Skeletons
from skobj_ros.networks.checkpoint import load_checkpoint, ModelMeta
from skobj_ros.paths import default_model_path


def test_vectorized_rule_equals_the_per_frame_rule():
    rng = np.random.default_rng(3)
    kp = rng.uniform(0, 1900, (40, 4, 17, 2))
    kp[rng.random((40, 4, 17)) < 0.2] = 0.0  # missing joints do not widen the box
    valid = rng.random((40, 4)) < 0.7
    rows = active_rows(kp, valid, (960, 540), min_area=200000.0)
    for t in range(40):
        who = np.flatnonzero(valid[t])
        k = active_person(kp[t, who], np.full((len(who), 4), np.nan), (960, 540), 200000.0)
        assert rows[t] == (-1 if k is None else who[k])


def test_auto_is_what_the_checkpoint_was_trained_with():
    meta = ModelMeta(class_names=('a', 'b'))
    assert resolve_selection('auto', meta) == 'worker'  # no record: the default rule
    active = ModelMeta(class_names=('a', 'b'),
                       provenance={'dataset': {'path': 'x.pkl', 'person_selection': 'active'}})
    assert resolve_selection('auto', active) == 'active'
    assert resolve_selection('all', active) == 'all'
    with pytest.raises(ValueError, match="person_selection='some'"):
        resolve({'person_selection': 'some'})


def _frames(stream, walker=False):
    """Return the stream's frames; with ``walker`` a second person crosses the top edge."""
    n = stream['keypoint'].shape[1]
    out = []
    rng = np.random.default_rng(5)
    shape = rng.uniform(-60, 60, (17, 2)) + np.array([0.0, 90.0])
    for i in range(n):
        kp, sc = stream['keypoint'][:1, i], stream['keypoint_score'][:1, i]
        ids = np.zeros(1, np.int64)
        if walker and 30 <= i < n - 30:
            x = 100 + 1700 * (i - 30) / max(1, n - 60)
            other = (shape + np.array([x, 0.0]))[None].astype(np.float32)
            kp = np.concatenate([kp, other])
            sc = np.concatenate([sc, np.full((1, 17), 0.9, np.float32)])
            ids = np.array([0, 7])
        seen = stream['object_score'][i] > 0
        stamp = i / stream['fps']
        out.append((Skeletons(stamp=stamp, keypoints=kp, scores=sc, persons=ids),
                    Objects(stamp=stamp, xy=stream['object_xy'][i][seen],
                            scores=stream['object_score'][i][seen],
                            class_ids=stream['object_class'][i][seen])))
    return out


@pytest.fixture(scope='module')
def bundled():
    path = default_model_path()
    if path is None:
        pytest.skip('no bundled model')
    return load_checkpoint(str(path))


def _run(bundled, frames, selection):
    """Return the results of the stride ticks over ``frames`` (one batched forward pass)."""
    model, meta, cid = bundled
    core = Recognizer(make_backend('eager', model), meta, cid,
                      RecognizerConfig(person_selection=selection))
    snaps, stride = [], core.config.stride_sec
    next_tick = stride
    for sk, ob in frames:
        while sk.stamp > next_tick + 1e-9:
            snap, _ = core.snapshot(now=next_tick)
            snaps.append(snap)
            next_tick += stride
        core.add_skeletons(sk)
        core.add_objects(ob)
    return run_batch([(core, s) for s in snaps if s is not None], core.backend)


def test_a_passer_by_changes_all_and_not_active_or_worker(bundled):
    stream = generate_stream(n_segments=2, seed=11)
    clean, crossed = _frames(stream), _frames(stream, walker=True)
    # The walker is in the windows the 'all' clip encodes, as a second row.
    window = [sk for sk, _ in crossed[40:90]]
    assert frames_to_clip(window)['keypoint'].shape[0] == 2
    assert frames_to_clip(window, person_selection='active')['keypoint'].shape[0] == 1
    base = _run(bundled, clean, 'all')
    assert len(base) >= 5
    with_all = _run(bundled, crossed, 'all')
    with_active = _run(bundled, crossed, 'active')
    with_worker = _run(bundled, crossed, 'worker')
    assert [r['person_selection'] for r in with_active[:1]] == ['active']
    assert {r['person_track'] for r in with_worker} == {0}

    def probs(results):
        return np.array([[r['scores'][c] for c in sorted(r['scores'])] for r in results])
    assert np.abs(probs(with_all) - probs(base)).max() > 1e-3
    assert np.abs(probs(with_active) - probs(base)).max() < 1e-6
    assert np.abs(probs(with_worker) - probs(base)).max() < 1e-6
    assert [r['persons'] for r in with_active] == [1] * len(with_active)


def _person(x, y, size=400.0, wave=None):
    """Return a standing COCO-17 figure ``[T, 17, 2]`` about (x, y); ``wave`` moves the wrists."""
    rng = np.random.default_rng(int(x))
    shape = rng.uniform(-0.2, 0.2, (17, 2)) * size + [0.0, -0.5 * size]
    shape[9:11] = [[-0.25 * size, -0.5 * size], [0.25 * size, -0.5 * size]]
    t = 30
    out = np.repeat((shape + [x, y])[None], t, axis=0)
    if wave is not None:
        out[:, 9:11, 1] += wave * size * np.sin(np.arange(t) / 2.0)[:, None]
    return out


def test_the_worker_is_the_one_at_the_parts_whose_hands_move():
    worker = _person(600, 800, wave=0.15)
    idle = _person(960, 560)  # the bystander stands in the image centre, still
    kp = np.stack([idle, worker]).astype(np.float32)
    score = np.full(kp.shape[:3], 0.9, np.float32)
    parts = worker[:, [9], :] + [[10.0, 5.0]]  # a part in the worker's hand
    obj = {'object_xy': parts.astype(np.float32), 'object_score': np.full((30, 1), 0.8)}
    clip = {'keypoint': kp, 'keypoint_score': score, 'img_shape': (1080, 1920),
            'total_frames': 30, 'person_id': np.array([4, 9]), **obj}
    out = select_worker(clip)
    assert out['person_track'] == 9 and out['person_tracks'] == [9]
    np.testing.assert_array_equal(out['keypoint'][0], kp[1])
    # IKEA ASM's rule takes the bystander: he is nearest the centre
    assert select_persons(clip, 'active')['person_tracks'] == [4]
    assert select_persons(clip, 'all')['person_tracks'] == [4, 9]
    # the worker of the windows before keeps the role against a busier newcomer at the parts
    newcomer = _person(960, 560, wave=0.2)
    both = np.concatenate([parts, newcomer[:, [9], :]], axis=1).astype(np.float32)
    busy = dict(clip, keypoint=np.stack([newcomer, worker]).astype(np.float32),
                object_xy=both, object_score=np.full((30, 2), 0.8))
    assert select_worker(busy)['person_track'] == 4
    assert select_worker(busy, prefer=9, held_sec=10.0)['person_track'] == 9
    # joints below the floor do not count: a worker seen only that weakly is nobody
    weak_scores = score.copy()
    weak_scores[1] = 0.2
    weak = dict(clip, keypoint_score=weak_scores)
    assert select_worker(weak, score_floor=0.3)['person_track'] == 4


def test_an_id_switch_is_stitched_into_one_worker():
    worker = _person(700, 800, wave=0.1)
    kp = np.zeros((3, 30, 17, 2), np.float32)
    score = np.zeros((3, 30, 17), np.float32)
    kp[0, :12], score[0, :12] = worker[:12], 0.9   # id 1, then the tracker calls him 2
    kp[1, 12:], score[1, 12:] = worker[12:], 0.9
    kp[2], score[2] = _person(1500, 800), 0.9        # a bystander all along
    obj = {'object_xy': worker[:, [9], :].astype(np.float32),
           'object_score': np.full((30, 1), 0.8)}
    anchor, rows = worker_rows(kp, score, obj['object_xy'], obj['object_score'], (1080, 1920))
    assert anchor in (0, 1) and set(rows.tolist()) == {0, 1}
    out = select_worker({'keypoint': kp, 'keypoint_score': score, 'img_shape': (1080, 1920),
                         'total_frames': 30, 'person_id': np.array([1, 2, 5]), **obj})
    assert sorted(out['person_tracks']) == [1, 2]
    np.testing.assert_allclose(out['keypoint'][0], worker, atol=1e-3)


def test_detections_without_ids_are_linked_into_tracks():
    a, b = _person(500, 800, wave=0.1), _person(1400, 800)
    kp = np.zeros((2, 30, 17, 2), np.float32)
    kp[0], kp[1] = a, b
    kp[0, 10:20], kp[1, 10:20] = b[10:20], a[10:20]  # detection order swaps for 10 frames
    score = np.full((2, 30, 17), 0.9, np.float32)
    linked, linked_score = link_tracks(kp, score)
    assert linked.shape[0] == 2 and (linked_score > 0).all()
    first = int(np.argmin(np.abs(linked[:, 0, 0, 0] - a[0, 0, 0])))
    np.testing.assert_allclose(linked[first], a, atol=1e-3)
    np.testing.assert_allclose(linked[1 - first], b, atol=1e-3)


def test_select_persons_transform_keeps_one_row_for_training():
    kp = np.stack([_person(600, 800, wave=0.1), _person(1500, 700)]).astype(np.float32)
    clip = {'keypoint': kp, 'keypoint_score': np.full(kp.shape[:3], 0.9, np.float32),
            'img_shape': (1080, 1920), 'total_frames': 30}
    assert SelectPersons('worker')(clip)['keypoint'].shape[0] == 1
    assert SelectPersons('all')(clip)['keypoint'].shape[0] == 2
    with pytest.raises(ValueError, match='person_selection'):
        SelectPersons('everyone')
