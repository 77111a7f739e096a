"""The task model (which action follows which) and the smoother's task mode."""

import json

import numpy as np
import pytest

from skobj_ros.core.smoothing import LabelSmoother
from skobj_ros.core.task_model import (fit, for_checkpoint, load, save, sidecar_path,
                                       TaskModel, TaskModelError, uniform)

NAMES = ('a', 'b', 'c', 'd')
#: Two recordings of the script a -> b -> c (the second goes back to a).
RECORDINGS = [[(0.0, 2.0, 'a'), (2.0, 5.0, 'b'), (5.0, 6.0, 'c')],
              [(0.0, 1.0, 'a'), (1.0, 2.5, 'b'), (2.5, 4.0, 'b'), (4.0, 7.0, 'a')]]


def probs(**named):
    """Return a probability vector over NAMES with the given entries, the rest shared."""
    v = np.array([named.get(n, np.nan) for n in NAMES])
    rest = 1.0 - np.nansum(v)
    v[np.isnan(v)] = rest / np.isnan(v).sum()
    return v


def scripted():
    """Return the model of a -> b -> c (c -> a), 0.1 of every row spread, 3 s actions."""
    rows = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 0], [1 / 3, 1 / 3, 1 / 3, 0]])
    return TaskModel(NAMES, (3.0,) * 4, tuple(map(tuple, rows)), deviation=0.1)


def test_fit_counts_next_actions_and_uncut_durations():
    model = fit(RECORDINGS, NAMES, deviation=0.0)
    rows = np.asarray(model.transitions)
    # touching b pieces are one action; a -> b twice, b -> c once and b -> a once
    np.testing.assert_allclose(rows[0], [0, 1, 0, 0])
    np.testing.assert_allclose(rows[1], [0.5, 0, 0.5, 0])
    np.testing.assert_allclose(rows[3], [1 / 3, 1 / 3, 1 / 3, 0])  # never seen: leaves evenly
    # b's two segments are inside their recordings (3 s each); a and c only at the ends
    assert model.mean_duration_s[1] == pytest.approx(3.0)
    assert model.mean_duration_s[0] == pytest.approx((2.0 + 1.0 + 3.0) / 3)
    assert model.mean_duration_s[2] == pytest.approx(1.0)
    assert model.mean_duration_s[3] == pytest.approx(3.0)  # unseen: the mean uncut action


def test_fit_refuses_a_label_outside_the_classes():
    with pytest.raises(TaskModelError, match="label 'x' at 1.00-2.00 s"):
        fit([[(0.0, 1.0, 'a'), (1.0, 2.0, 'x')]], NAMES)


def test_step_stays_by_duration_and_moves_by_the_script():
    model = scripted()
    m = model.step(0.25)
    np.testing.assert_allclose(m.sum(1), 1.0)
    stay = np.exp(-0.25 / 3.0)
    assert m[0, 0] == pytest.approx(stay)
    assert m[0, 1] == pytest.approx((1 - stay) * (0.9 + 0.1 / 3))  # the scripted next action
    assert m[0, 2] == pytest.approx((1 - stay) * 0.1 / 3)  # any other: the deviation share


def test_file_round_trip_sidecar_and_errors(tmp_path):
    model = fit(RECORDINGS, NAMES, source='test')
    ckpt = tmp_path / 'station.safetensors'
    assert sidecar_path(ckpt) == tmp_path / 'station.task.json'
    save(sidecar_path(ckpt), model)
    back, where = for_checkpoint('', ckpt, NAMES)
    assert where == str(tmp_path / 'station.task.json')
    np.testing.assert_allclose(back.transitions, model.transitions, atol=1e-6)
    assert back.source == 'test'
    # no file beside the checkpoint: any action may follow any
    alone, where = for_checkpoint('', tmp_path / 'other.safetensors', NAMES)
    assert where == 'uniform' and alone.deviation == 1.0
    with pytest.raises(TaskModelError, match=r"class 1 is 'b', the checkpoint has 'x'"):
        for_checkpoint(str(sidecar_path(ckpt)), ckpt, ('a', 'x', 'c', 'd'))
    bad = tmp_path / 'bad.json'
    bad.write_text(json.dumps({'schema': 'other'}))
    with pytest.raises(TaskModelError, match="bad.json: schema 'other'"):
        load(bad)
    data = model.to_json()
    data['transitions'][0] = [0.5, 0.5, 0, 0]  # a diagonal entry: not a next action
    bad.write_text(json.dumps(data))
    with pytest.raises(TaskModelError, match='zero diagonal'):
        load(bad)


def run(smoother, windows, dt=0.25):
    return [smoother.update(p, dt * (t + 1)) for t, p in enumerate(windows)]


def test_the_script_decides_an_ambiguous_change():
    # after a run of a, one window leans to c over b: the script expects b next
    windows = [probs(a=0.9)] * 8 + [probs(a=0.1, b=0.4, c=0.45)]
    task = run(LabelSmoother(NAMES, mode='task', evidence_weight=3.0, task=scripted()), windows)
    free = run(LabelSmoother(NAMES, mode='task', evidence_weight=3.0), windows)
    assert task[-1].label == 'b'
    assert free[-1].label == 'c'  # no script: the window's own lean


def test_task_mode_discounts_an_unscripted_flicker_and_follows_a_change():
    s = LabelSmoother(NAMES, mode='task', evidence_weight=3.0, task=scripted())
    got = run(s, [probs(a=0.9)] * 8 + [probs(d=0.7, a=0.2)] + [probs(a=0.9)]
              + [probs(b=0.8)] * 2)
    assert [d.label for d in got[7:]] == ['a', 'a', 'a', 'b', 'b']
    assert got[-1].windows == 12 and got[-1].score > 0.9  # the belief, after 12 windows
    assert got[-1].started == pytest.approx(0.25 * 11)  # b's first window


def test_task_mode_restarts_on_reset_and_a_mode_change():
    s = LabelSmoother(NAMES, mode='task', evidence_weight=3.0, task=scripted())
    run(s, [probs(a=0.9)] * 8)
    s.reset()
    d = s.update(probs(d=0.7), 10.0)  # a fresh stream: the window alone decides
    assert (d.label, d.windows) == ('d', 1)
    s.configure(mode='mean')
    s.configure(mode='task')
    assert s.update(probs(c=0.6), 10.25).label == 'c'  # no belief carried over


def test_switch_ratio_holds_a_wavering_belief_and_follows_a_clear_change():
    windows = [probs(a=0.6, b=0.3), probs(a=0.2, b=0.7), probs(a=0.7, b=0.2),
               probs(a=0.2, b=0.7), probs(b=0.9), probs(b=0.9)]
    plain = run(LabelSmoother(NAMES, mode='task'), windows)
    held = run(LabelSmoother(NAMES, mode='task', switch_ratio=2.0), windows)
    assert [d.label for d in plain] == ['a', 'b', 'a', 'b', 'b', 'b']  # flickers
    assert [d.label for d in held] == ['a', 'a', 'a', 'a', 'b', 'b']  # one switch
    assert held[1].score < 0.5 < plain[1].score  # the score published is the held one's belief
    assert held[4].started == pytest.approx(0.25 * 4)  # b's own run since the held windows
    with pytest.raises(ValueError, match='switch_ratio=0.5'):
        LabelSmoother(NAMES, mode='task', switch_ratio=0.5)


def test_evidence_weight_and_task_classes_are_checked():
    with pytest.raises(ValueError, match='evidence_weight=0'):
        LabelSmoother(NAMES, mode='task', evidence_weight=0)
    with pytest.raises(TaskModelError, match='not the checkpoint'):
        LabelSmoother(('a', 'b'), mode='task', task=scripted())
    assert uniform(NAMES).step(0.25)[0, 1] == pytest.approx(
        (1 - np.exp(-0.25 / 3.0)) / 3)


def test_fit_task_model_from_a_bag_is_what_the_recognizer_uses(tmp_path, capsys):
    from skobj_ros.bags.demo_bag import make_demo_bag
    from skobj_ros.bags.infer import build_recognizer, resolve_params
    from skobj_ros.datasets.synth import ACTIONS
    from skobj_ros.networks.checkpoint import make_random_checkpoint
    from skobj_ros.tools import fit_task_model
    bag = tmp_path / 'cell.mcap'
    make_demo_bag(bag, seconds=8.0, seed=3)
    ckpt = tmp_path / 'station.safetensors'
    make_random_checkpoint(ckpt, class_names=list(ACTIONS))
    assert fit_task_model.main(['--model', str(ckpt), str(bag)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f'{sidecar_path(ckpt)}: 15 classes from 1 bags (ground_truth topic)')
    fitted = load(sidecar_path(ckpt))
    # the demo stream opens with the LACK program: flip the top, then pick up a leg
    first = fitted.class_names.index('flip table top')
    assert fitted.class_names[int(np.argmax(fitted.transitions[first]))] == 'pick up leg'
    core = build_recognizer(resolve_params({'model_path': str(ckpt), 'smoothing_mode': 'task',
                                            'num_threads': 1, 'backend': 'eager'}))
    np.testing.assert_allclose(core.smoother.task.transitions, fitted.transitions)
    core.reconfigure(evidence_weight=2.0)  # a runtime parameter, as the node applies it
    assert core.smoother.evidence_weight == 2.0
    with pytest.raises(ValueError, match='evidence_weight'):
        core.reconfigure(evidence_weight=0.0)
    assert core.smoother.evidence_weight == 2.0
    # a checkpoint of other classes: one line naming the label, exit 2, no file
    other = tmp_path / 'other.safetensors'
    make_random_checkpoint(other, class_names=['legs', 'rest'])
    assert fit_task_model.main(['--model', str(other), str(bag)]) == 2
    err = capsys.readouterr().err
    assert err.startswith('fit-task-model: label ') and err.count('\n') == 1
    assert not sidecar_path(other).exists()
    # the same bag through a label map into the checkpoint's classes: every leg step is 'legs'
    lmap = tmp_path / 'map.csv'
    lmap.write_text('label,class\n' + ''.join(
        f'{a},{"legs" if "leg" in a else "rest"}\n' for a in ACTIONS))
    assert fit_task_model.main(['--model', str(other), str(bag), '--label-map', str(lmap)]) == 0
    mapped = load(sidecar_path(other))
    assert 'mapped by' in capsys.readouterr().out and mapped.class_names == ('legs', 'rest')
    assert mapped.successors(0) == [(1, pytest.approx(1.0))]  # leg steps, then the rest
    lmap.write_text('label,class\nflip table top,rest\n')  # lists too few labels
    assert fit_task_model.main(['--model', str(other), str(bag), '--label-map', str(lmap)]) == 2
    assert 'is not in the label map' in capsys.readouterr().err


def test_a_file_of_rounded_rows_loads_with_rows_that_sum_to_one(tmp_path):
    rows = np.random.default_rng(0).random((15, 15))
    np.fill_diagonal(rows, 0.0)
    rows /= rows.sum(1, keepdims=True)
    names = tuple(f'c{i}' for i in range(15))
    path = tmp_path / 'r.task.json'
    save(path, TaskModel(names, (2.0,) * 15, tuple(map(tuple, rows))))  # 6 decimals written
    back = np.asarray(load(path).transitions)
    np.testing.assert_allclose(back.sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose(back, rows, atol=1e-5)


def test_switch_margin_waits_for_one_of_two_new_candidates():
    # a ends; b and c share the belief for two windows, then c wins
    windows = [probs(a=0.9)] * 4 + [probs(a=0.1, b=0.47, c=0.4), probs(a=0.05, b=0.45, c=0.48),
                                    probs(a=0.05, c=0.9), probs(c=0.9)]
    plain = run(LabelSmoother(NAMES, mode='task'), windows)
    held = run(LabelSmoother(NAMES, mode='task', switch_margin=2.0), windows)
    assert [d.label for d in plain[4:]] == ['a', 'b', 'c', 'c']  # names b, switches again
    assert [d.label for d in held[4:]] == ['a', 'a', 'c', 'c']  # one switch, to c
    # a clear change goes on the same window, margin or not
    clear = [probs(a=0.9)] * 4 + [probs(a=0.05, b=0.9)] * 3
    assert ([d.label for d in run(LabelSmoother(NAMES, mode='task', switch_margin=5.0), clear)]
            == [d.label for d in run(LabelSmoother(NAMES, mode='task'), clear)]
            == ['a'] * 5 + ['b'] * 2)
    with pytest.raises(ValueError, match='switch_margin=0.5'):
        LabelSmoother(NAMES, mode='task', switch_margin=0.5)
