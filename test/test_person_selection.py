"""person_selection: the active-person rule online, and what a bystander does to each setting."""

import numpy as np
import pytest
from skobj_ros.backends import make_backend
from skobj_ros.core.cameras import run_batch
from skobj_ros.core.frames import Objects, Skeletons
from skobj_ros.core.params import resolve
from skobj_ros.core.persons import active_person, active_rows, resolve_selection
from skobj_ros.core.recognizer import Recognizer, RecognizerConfig
from skobj_ros.core.window import frames_to_clip
from skobj_ros.datasets.synth import generate_stream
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
    assert resolve_selection('auto', meta) == 'all'  # no record: the synthetic sets' choice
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


def test_a_passer_by_changes_all_and_not_active(bundled):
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
    assert [r['person_selection'] for r in with_active[:1]] == ['active']

    def probs(results):
        return np.array([[r['scores'][c] for c in sorted(r['scores'])] for r in results])
    assert np.abs(probs(with_all) - probs(base)).max() > 1e-3
    assert np.abs(probs(with_active) - probs(base)).max() < 1e-6
    assert [r['persons'] for r in with_active] == [1] * len(with_active)
