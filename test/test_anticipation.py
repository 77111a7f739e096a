"""What comes next: next_actions / next_in_s from the task model, and their scores."""

import json

import numpy as np
import pytest

from skobj_ros.core.anticipation import (anticipate, baselines, next_probabilities, NONE, Pace,
                                         PACE_BOUNDS, PACE_MIN_ACTION_S, PACE_PRIOR_ACTIONS)
from skobj_ros.core.recognizer import Recognizer, RecognizerConfig, Snapshot
from skobj_ros.core.task_model import fit, load, QUANTILE_LEVELS, save, TaskModel, uniform
from skobj_ros.training.metrics import (anticipation_counts, ANTICIPATION_KEYS,
                                        anticipation_metrics, pool_anticipation)

NAMES = ('a', 'b', 'c', 'NA')
#: a -> b -> c, then c -> a (70 %) or a pause (30 %); the pause -> a. Every action 2-4 s.
ROWS = ((0, 1, 0, 0), (0, 0, 1, 0), (0.7, 0, 0, 0.3), (1, 0, 0, 0))
EVEN = tuple(tuple(np.linspace(2.0, 4.0, len(QUANTILE_LEVELS))) for _ in NAMES)


def script(deviation=0.1, quantiles=EVEN):
    return TaskModel(NAMES, (3.0,) * 4, ROWS, deviation=deviation,
                     duration_quantiles_s=quantiles)


def sure(index, n=len(NAMES)):
    """Return a belief all on ``index`` but the filter's floor."""
    b = np.full(n, 1e-6)
    b[index] = 1.0
    return b / b.sum()


def labels(anticipation):
    return [label for label, _ in anticipation.next_actions]


def test_next_actions_follow_the_script_and_never_name_the_current_action():
    task = script()
    for current in range(len(NAMES)):
        got = anticipate(task, sure(current), current, 1.0)
        assert got.source == 'task_model' and NAMES[current] not in labels(got)
        assert 1 <= len(got.next_actions) <= 3
        probs = [p for _, p in got.next_actions]
        assert all(0 <= p <= 1 for p in probs)
    after_c = anticipate(task, sure(2), 2, 1.0)
    assert labels(after_c)[:2] == ['a', 'NA']  # the script's two successors, best first
    assert after_c.next_actions[0][1] == pytest.approx(0.9 * 0.7 + 0.1 / 3, abs=1e-4)


def test_a_pause_is_offered_only_where_the_script_has_one():
    task = script()
    # after a: b, then (the action after next) c; no pause within two steps of a
    assert labels(anticipate(task, sure(0), 0, 1.0)) == ['b', 'c']
    # after b: c, then a or the pause (c's two successors), listed after the scripted next one
    after_b = anticipate(task, sure(1), 1, 1.0)
    assert labels(after_b) == ['c', 'a', 'NA']
    assert after_b.next_actions[2][1] == pytest.approx(0.1 / 3, abs=1e-4)  # not next by script
    assert labels(anticipate(task, sure(2), 2, 1.0))[:2] == ['a', 'NA']


def test_a_belief_already_on_the_next_action_brings_its_successors_in():
    task = script()
    # published a, but the filter already believes b at 40 %: the worker may be at b
    belief = np.array([0.6, 0.4, 0.0, 0.0])
    p, scripted, after = next_probabilities(task, belief, 0)
    assert p[0] == scripted[0] == after[0] == 0.0
    assert p.sum() == pytest.approx(1.0) and p[1] > p[2] > p[3]
    assert labels(anticipate(task, belief, 0, 1.0))[:2] == ['b', 'c']


def test_next_in_s_is_the_median_rest_and_counts_down_to_zero():
    task = script()  # durations spread evenly over 2-4 s
    rest = [task.remaining_s(0, t) for t in np.arange(0.0, 5.0, 0.25)]
    assert rest[0] == pytest.approx(3.0, abs=0.03)  # the median of 2-4 s
    assert task.remaining_s(0, 3.0) == pytest.approx(0.5, abs=0.03)  # the rest of 3-4 s
    assert all(r >= 0 for r in rest)
    assert all(b <= a for a, b in zip(rest, rest[1:]))  # never goes up
    assert all(b < a for a, b in zip(rest[:14], rest[1:15]))  # falls while the action goes on
    assert task.remaining_s(0, 4.5) == 0.0  # longer than any recorded: due now
    # without quantiles (a file written before them): the mean less the time gone
    old = script(quantiles=None)
    assert old.remaining_s(0, 1.0) == pytest.approx(2.0) and old.remaining_s(0, 5.0) == 0.0


def test_a_script_free_model_says_so_instead_of_guessing():
    task = uniform(NAMES)
    assert not task.scripted and anticipate(task, sure(0), 0, 1.0) == NONE
    assert NONE.as_result() == {'next_actions': [], 'next_in_s': None, 'next_source': 'none',
                                'pace': None}
    assert baselines(task) == {'successors': None, 'frequent': None, 'durations': None}


def test_fit_writes_duration_quantiles_that_round_trip(tmp_path):
    recordings = [[(0.0, 1.0, 'a'), (1.0, 3.0, 'b'), (3.0, 7.0, 'c'), (7.0, 9.0, 'a'),
                   (9.0, 12.0, 'b'), (12.0, 13.0, 'NA')]]
    model = fit(recordings, NAMES)
    q = np.asarray(model.duration_quantiles_s)
    assert q.shape == (4, len(QUANTILE_LEVELS))
    assert q[1, 0] == pytest.approx(2.0) and q[1, -1] == pytest.approx(3.0)  # b: 2 s and 3 s
    save(tmp_path / 'm.task.json', model)
    back = load(tmp_path / 'm.task.json')
    assert back.remaining_s(1, 0.5) == pytest.approx(model.remaining_s(1, 0.5), abs=1e-3)
    data = json.loads((tmp_path / 'm.task.json').read_text())
    del data['duration_quantiles_s']  # a file of the first version of the schema
    (tmp_path / 'old.task.json').write_text(json.dumps(data))
    assert load(tmp_path / 'old.task.json').duration_quantiles_s is None
    data['duration_quantiles_s'] = [[3.0, 2.0] + [4.0] * 19] * 4
    (tmp_path / 'bad.task.json').write_text(json.dumps(data))
    with pytest.raises(ValueError, match='duration_quantiles_s: must be 4 rows of 21'):
        load(tmp_path / 'bad.task.json')


def test_baselines_rank_the_script():
    base = baselines(script())
    assert base['successors']['c'] == ['a', 'NA'] and base['successors']['a'] == ['b']
    assert base['frequent'][0] == 'a'  # a follows c and every pause
    assert base['durations'] == dict.fromkeys(NAMES, 3.0)


class _Meta:
    class_names = NAMES
    object_mode = 'all'
    modality = 'both'
    model_type = 'pc3d'


def _snap(stamp):
    return Snapshot(clip={}, stamp=stamp, window_start=stamp - 1.5, frames=20, persons=1,
                    object_frames=20, newest_received=stamp)


def test_the_recognizer_result_counts_down_as_the_action_goes_on():
    core = Recognizer.__new__(Recognizer)  # make_result only: no network, no encoder
    core.config, core.meta, core.checkpoint_id = RecognizerConfig(), _Meta(), 'test'
    from skobj_ros.core.smoothing import LabelSmoother, settings_of
    core.smoother = LabelSmoother(NAMES, task=script(), **settings_of(core.config))
    core._pace = Pace()
    results = [core.make_result(_snap(10.0 + 0.25 * i), [0.85, 0.05, 0.05, 0.05])
               for i in range(10)]
    assert all(r['schema'] == 'skobj_ros/action_result/2' for r in results)
    assert all(r['smoothed_label'] == 'a' and r['next_source'] == 'task_model' for r in results)
    assert all(r['next_actions'][0]['label'] == 'b' for r in results)
    left = [r['next_in_s'] for r in results]
    assert all(x >= 0 for x in left) and all(b < a for a, b in zip(left, left[1:]))
    # the median rest of a 2-4 s action: 3 s less the time gone, while under 2 s have gone
    np.testing.assert_allclose(left[:8], 3.0 - 0.25 * np.arange(8), atol=0.03)
    json.dumps(results)  # what the node publishes: plain JSON
    # the worker moves on to b: the published action changes, b's successors come next
    for i in range(10, 20):
        r = core.make_result(_snap(10.0 + 0.25 * i), [0.05, 0.85, 0.05, 0.05])
    assert r['smoothed_label'] == 'b' and r['next_actions'][0]['label'] == 'c'
    assert 'b' not in [n['label'] for n in r['next_actions']]
    # a took 2.5 s against the script's 3 s median: one measure, shrunk toward 1
    assert r['pace'] == pytest.approx((2.5 / 3.0) ** (1 / (1 + PACE_PRIOR_ACTIONS)), abs=2e-3)
    assert results[0]['pace'] == 1.0  # nothing finished yet: the script's pace


# -- the worker's pace ------------------------------------------------------------------------
def _decisions(lengths, labels=None, start=0.0, stream=0):
    """Return SmoothedDecisions, one per 0.25 s, of published actions of these lengths."""
    from skobj_ros.core.smoothing import SmoothedDecision
    out, t = [], start
    for k, length in enumerate(lengths):
        index = k % 3
        label = NAMES[index] if labels is None else labels[k]
        for s in np.arange(t, t + length - 1e-9, 0.25):
            out.append(SmoothedDecision(label=label, label_index=index, score=0.9, windows=1,
                                        started=t, stream=stream))
        t += length
    return out


def test_pace_follows_a_slow_worker_and_stretches_the_countdown():
    task, pace = script(), Pace()  # every action 2-4 s: the median 3 s
    factors = [pace.update(task, d) for d in _decisions([4.5] * 12)]  # 1.5x slower throughout
    assert factors[0] == 1.0  # no action finished yet
    assert all(b >= a for a, b in zip(factors, factors[1:]))  # more evidence, nearer 1.5
    n = 11  # finished actions
    assert factors[-1] == pytest.approx(1.5 ** (n / (n + PACE_PRIOR_ACTIONS)))
    slow = anticipate(task, sure(0), 0, 1.0, pace=1.5)
    assert slow.next_in_s == pytest.approx(1.5 * task.remaining_s(0, 1.0 / 1.5))
    assert slow.next_in_s > anticipate(task, sure(0), 0, 1.0).next_in_s
    assert slow.as_result()['pace'] == 1.5
    fast = Pace()
    for d in _decisions([0.75] * 200):  # 4x faster than the script: held at the bound
        got = fast.update(task, d)
    assert got == PACE_BOUNDS[0]


def test_pace_ignores_flicker_and_the_unknown_label_and_restarts_with_the_stream():
    task, pace = script(), Pace()
    flicker = PACE_MIN_ACTION_S - 0.25
    for d in _decisions([3.0, flicker, 3.0, flicker, 3.0]):
        pace.update(task, d)
    assert pace.factor == 1.0  # two 3 s actions (the median) finished, the flickers not counted
    unknown = Pace()
    for d in _decisions([6.0, 6.0, 6.0], labels=['unknown', 'unknown', 'b']):
        unknown.update(task, d)
    assert unknown.factor == 1.0  # the unknown label's lengths measure nothing
    for d in _decisions([6.0] * 4, start=9.5):
        pace.update(task, d)
    # the 3 s action going on ends at 9.5 s (one more measure of 1), then three of 6 s (2x)
    assert pace.factor == pytest.approx(2.0 ** (3 / 6 * 6 / (6 + PACE_PRIOR_ACTIONS)))
    restarted = _decisions([3.0], start=100.0, stream=1)[0]
    assert pace.update(task, restarted) == 1.0  # a new stream: the worker may be another
    assert Pace().update(uniform(NAMES), _decisions([3.0])[0]) == 1.0  # no script: no pace


# -- the scores ---------------------------------------------------------------------------------
TRUTH = [(0.0, 3.0, 'a'), (3.0, 6.0, 'b'), (6.0, 7.5, 'c'), (7.5, 10.0, 'a')]
SUCCESSORS = {'a': ['b'], 'b': ['c'], 'c': ['a', 'NA'], 'NA': ['a']}


def test_next_action_scores_on_a_hand_made_stream():
    # one decision every 0.5 s from 0.5 s: right about b and c, wrong about the a after c
    decisions = []
    for t in np.arange(0.5, 10.0, 0.5):
        current = 'a' if t < 3.5 else 'b' if t < 6.5 else 'c' if t < 8.0 else 'a'
        nxt = {'a': ['b'], 'b': ['c', 'a'], 'c': ['NA', 'b', 'a']}[current]
        decisions.append((t, nxt, 1.0))
    m = anticipation_metrics(TRUTH, decisions, SUCCESSORS, ['a', 'b', 'c', 'NA'],
                             dict.fromkeys(NAMES, 3.0))
    assert set(m) == set(ANTICIPATION_KEYS)
    # 1 s before b (2.0: a, says b), c (5.0: b, says c) and a (6.5: c, says NA, b, a)
    assert m['next_points_1s'] == 3
    assert m['next_top1_1s'] == pytest.approx(2 / 3) and m['next_top3_1s'] == 1.0
    # 2 s before: b (1.0: says b) and c (4.0: says c); a at 5.5 is during b, not c: unscored
    assert m['next_points_2s'] == 2 and m['next_top1_2s'] == 1.0
    assert m['task_next_top1_1s'] == 1.0 and m['task_next_top1_2s'] == 1.0
    assert m['frequent_next_top1_1s'] == pytest.approx(1 / 3)  # 'a' only before the last a
    assert m['frequent_next_top3_1s'] == 1.0
    # next_in_s: only b and c have true ends and starts (a is cut at both ends of the truth)
    inner = [t for t, _, _ in decisions if 3.0 <= t < 7.5]
    assert m['next_in_windows'] == len(inner)
    want = np.mean([abs(1.0 - ((6.0 if t < 6.0 else 7.5) - t)) for t in inner])
    assert m['next_in_mae_s'] == pytest.approx(want)
    prior = np.mean([abs(max(0.0, 3.0 - (t - (3.0 if t < 6.0 else 6.0)))
                         - ((6.0 if t < 6.0 else 7.5) - t)) for t in inner])
    assert m['prior_next_in_mae_s'] == pytest.approx(prior)


def test_next_scores_without_next_actions_or_baselines_are_null_and_pool_by_counts():
    empty = anticipation_metrics(TRUTH, [(t, [], None) for t in np.arange(0.5, 10, 0.5)])
    assert empty['next_points_1s'] == 0 and empty['next_top1_1s'] is None
    assert empty['next_in_mae_s'] is None and empty['task_next_top1_1s'] is None
    right = anticipation_counts(TRUTH, [(2.0, ['b'], 1.0), (5.0, ['c'], 1.0)])
    wrong = anticipation_counts(TRUTH, [(2.0, ['c'], 1.0), (5.0, ['a'], 1.0)])
    pooled = pool_anticipation([right, wrong])
    # three starts each (the decision at 5.0 s is also in force 1 s before the last a)
    assert pooled['next_points_1s'] == 6 and pooled['next_top1_1s'] == 0.5
    assert pooled['task_next_top1_1s'] is None  # no baseline given
