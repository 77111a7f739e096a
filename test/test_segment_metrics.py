"""Stream scores (segmental F1, edit, delay, missed actions, switches) on hand-computed cases."""

import pytest
from skobj_ros.training.metrics import (edit_score, merge_segments, pool_counts,
                                        scene_spread, segment_metrics, segments_from_timeline,
                                        stream_counts, stream_metrics)


def every_second(labels, t0=0.0):
    """Decisions one second apart: ``[(t0 + i, label)]``."""
    return [(t0 + i, lab) for i, lab in enumerate(labels)]


def test_late_but_right_decisions():
    truth = [(0, 4, 'a'), (4, 6, 'b'), (6, 10, 'c')]
    # each new action is named one second after it starts
    m = segment_metrics(truth, every_second('aaaaabbccc'[1:], t0=1.0))
    # span [1, 10): a [1,5) b [5,7) c [7,10) against a [1,4) b [4,6) c [6,10)
    assert m['span_s'] == 9.0 and m['scored_windows'] == 9
    assert m['frame_accuracy'] == pytest.approx(7 / 9)
    assert m['window_top1'] == pytest.approx(7 / 9)
    # IoU a 3/4, b 1/3, c 3/4: all three match at 10 % and 25 %, two at 50 %
    assert m['f1_10'] == m['f1_25'] == 1.0
    assert m['f1_50'] == pytest.approx(2 / 3)
    assert m['edit'] == 1.0
    # a started before the first decision: only b and c have a start to be late for
    assert m['segments'] == 2 and m['missed_segments'] == 0
    assert m['delay_median_s'] == m['delay_p90_s'] == 1.0
    assert m['switches_per_min'] == m['truth_switches_per_min'] == pytest.approx(2 / 9 * 60)


def test_a_flicker_splits_a_segment():
    truth = [(0, 10, 'a')]
    m = segment_metrics(truth, every_second('aaaabaaaaa'))
    # a [0,4) IoU 0.4 matches at 10/25 % (then a [5,10) IoU 0.5 finds it taken); at 50 % only
    # a [5,10) matches; b is a false positive either way: P = 1/3, R = 1, F1 = 0.5
    assert m['f1_10'] == m['f1_25'] == m['f1_50'] == pytest.approx(0.5)
    assert m['edit'] == pytest.approx(1 - 2 / 3)  # [a, b, a] vs [a]: two deletions
    assert m['frame_accuracy'] == pytest.approx(0.9)
    assert m['delay_median_s'] == 0.0 and m['missed_segments'] == 0
    assert m['switches_per_min'] == pytest.approx(12.0) and m['truth_switches_per_min'] == 0


def test_a_short_action_never_named_is_missed():
    truth = [(0, 5, 'a'), (5, 6, 'b'), (6, 10, 'c')]
    m = segment_metrics(truth, every_second('aaaaaacccc'))
    assert m['segments'] == 3 and m['missed_segments'] == 1
    assert m['delay_median_s'] == 0.0
    assert m['f1_10'] == pytest.approx(0.8)  # 2 tp, 0 fp, 1 fn
    assert m['edit'] == pytest.approx(2 / 3)


def test_edit_score_is_the_normalized_levenshtein_distance():
    assert edit_score(list('kitten'), list('sitting')) == pytest.approx(1 - 3 / 7)
    assert edit_score([], []) == 1.0 and edit_score(['a'], []) == 0.0


def test_truth_from_per_frame_labels_and_bad_segments():
    assert segments_from_timeline([(0.0, 'a'), (1.0, 'a'), (2.0, 'b')]) == [
        (0.0, 2.0, 'a'), (2.0, 3.0, 'b')]
    assert merge_segments([(2, 3, 'a'), (0, 2, 'a'), (3, 4, 'b')]) == [
        (0.0, 3.0, 'a'), (3.0, 4.0, 'b')]
    with pytest.raises(ValueError, match=r'\(2.0, 2.0'):
        merge_segments([(2, 2, 'a')])
    with pytest.raises(ValueError, match='overlaps'):
        merge_segments([(0, 3, 'a'), (2, 4, 'b')])


def test_no_decisions_gives_no_figures():
    m = segment_metrics([(0, 1, 'a')], [])
    assert m['f1_25'] is None and m['delay_median_s'] is None and m['scored_windows'] == 0


def test_pooling_sums_segment_counts_and_takes_every_delay():
    one = stream_counts([(0, 10, 'a')], every_second('aaaabaaaaa'))   # tp 1, fp 2, fn 0 @10
    two = stream_counts([(0, 4, 'a'), (4, 6, 'b'), (6, 10, 'c')],
                        every_second('aaaaabbccc'[1:], t0=1.0))  # tp 3, fp 0, fn 0, delays 1, 1
    m = pool_counts([one, two])
    assert m['f1_10'] == pytest.approx(2 * (4 / 6) * 1 / (4 / 6 + 1))
    assert m['edit'] == pytest.approx((1 / 3 + 1) / 2)
    assert m['segments'] == 3 and m['delay_median_s'] == 1.0
    assert m['scored_windows'] == 19 and m['span_s'] == 19.0


def test_stream_metrics_has_smoothed_twins():
    truth = [(0, 10, 'a')]
    m = stream_metrics(truth, every_second('aaaabaaaaa'), every_second('a' * 10))
    assert m['f1_25'] == pytest.approx(0.5) and m['smoothed_f1_25'] == 1.0
    assert m['smoothed_switches_per_min'] == 0.0


def test_scene_spread_quantiles_and_a_bootstrap_over_scenes():
    correct, windows = [9, 8, 5, 10, 0], [10, 10, 10, 10, 0]  # the empty scene is left out
    f = scene_spread(correct, windows, resamples=500, seed=1)
    assert f['scenes'] == 4 and f['min'] == 0.5 and f['median'] == pytest.approx(0.85)
    assert f['p10'] == pytest.approx(0.5 + 0.3 * 0.3)  # linear between 0.5 and 0.8
    assert f['pooled'] == pytest.approx(32 / 40)
    assert 0.5 <= f['ci_low'] < f['pooled'] < f['ci_high'] <= 1.0
    assert scene_spread(correct, windows, resamples=500, seed=1) == f  # seeded
    assert scene_spread([], [])['pooled'] is None
    with pytest.raises(ValueError):
        scene_spread([1], [1, 2])
