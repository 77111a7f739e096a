"""The label smoother: running mean of the last k windows, resets, threshold."""

import numpy as np
import pytest

from skobj_ros.core.smoothing import check_settings, LabelSmoother

NAMES = ('a', 'b', 'c')


def onehot(i, p=0.8):
    v = np.full(3, (1.0 - p) / 2)
    v[i] = p
    return v


def test_k1_is_the_raw_decision():
    s = LabelSmoother(NAMES, windows=1)
    for t, i in enumerate([0, 1, 2, 1]):
        d = s.update(onehot(i), 0.5 * (t + 1))
        assert (d.label, d.label_index, d.windows) == (NAMES[i], i, 1)
        assert d.score == pytest.approx(0.8)


def test_mean_of_last_k_windows():
    s = LabelSmoother(NAMES, windows=3)
    seq = [onehot(0, 0.9), onehot(1, 0.8), onehot(1, 0.8), onehot(2, 0.9)]
    got = [s.update(p, 0.5 * (t + 1)) for t, p in enumerate(seq)]
    assert [d.windows for d in got] == [1, 2, 3, 3]
    assert got[1].label == 'a'          # a (0.9 + 0.1) / 2 = 0.5 vs b 0.425
    assert got[1].score == pytest.approx(0.5)
    assert got[2].label == 'b'          # b (0.05 + 0.8 + 0.8) / 3 = 0.55
    assert got[2].score == pytest.approx(0.55)
    np.testing.assert_allclose(got[3].score, np.mean(seq[1:], axis=0).max())
    assert got[3].label == 'b'          # one confident 'c' does not flip the label


def test_reset_stream_gap_and_backwards_restart_the_history():
    s = LabelSmoother(NAMES, windows=4)
    for t in range(3):
        s.update(onehot(0), 0.5 * (t + 1))
    d = s.update(onehot(1), 1.5 + 2.5)          # busy-skipped ticks: still one stream
    assert d.windows == 4
    s.configure(max_gap_sec=2.0)
    s.update(onehot(1), 4.5)
    d = s.update(onehot(1), 4.5 + 2.5)          # the optional gap check restarts it
    assert (d.label, d.windows) == ('b', 1)
    d = s.update(onehot(0), 7.5)
    assert d.windows == 2
    d = s.update(onehot(2), 1.0)                # stamps went back (bag loop)
    assert (d.label, d.windows) == ('c', 1)
    d = s.update(onehot(2), 1.0)                # the same window again is not a new one
    assert d.windows == 1
    s.update(onehot(2), 1.5)
    s.reset()                                   # the sliding window was reset
    d = s.update(onehot(0), 2.0)
    assert (d.label, d.windows) == ('a', 1)


def test_min_score_gives_the_unknown_label():
    s = LabelSmoother(NAMES, windows=2, min_score=0.5, unknown_label='idle')
    assert s.update(onehot(0, 0.9), 1.0).label == 'a'
    d = s.update(onehot(1, 0.9), 1.5)           # mean: a 0.475, b 0.475: below 0.5
    assert d.label == 'idle' and d.score == pytest.approx(0.475)
    d = s.update(onehot(2, 0.45), 2.0)          # b (0.9 + 0.275) / 2 = 0.5875 -> still fine
    assert d.label == 'b'
    d = s.update(np.array([0.4, 0.2, 0.4]), 2.5)  # mean c 0.425 < 0.5
    assert d.label == 'idle' and d.label_index == 2 and d.score == pytest.approx(0.425)


def test_configure_at_runtime_keeps_old_settings_when_bad():
    s = LabelSmoother(NAMES, windows=3)
    for t in range(3):
        s.update(onehot(0), 0.5 * (t + 1))
    s.configure(windows=1)                      # smaller k applies to the next decision
    d = s.update(onehot(1, 0.6), 2.0)
    assert (d.label, d.windows) == ('b', 1)
    for name, value, field in (('windows', 0, 'smoothing_windows'),
                               ('windows', 1.5, 'smoothing_windows'),
                               ('windows', True, 'smoothing_windows'),
                               ('min_score', 1.5, 'min_score'), ('min_score', -0.1, 'min_score'),
                               ('unknown_label', '', 'unknown_label'),
                               ('max_gap_sec', -1.0, 'max_gap_sec')):
        with pytest.raises(ValueError, match=field):
            s.configure(**{name: value})
    assert (s.windows, s.min_score, s.unknown_label) == (1, 0.0, 'unknown')


def test_check_settings_and_shape_errors():
    assert check_settings(1, 0.0, 'unknown') is None
    assert 'smoothing_windows' in check_settings(0, 0.0, 'unknown')
    with pytest.raises(ValueError, match='3 classes'):
        LabelSmoother(NAMES).update(np.ones(4) / 4, 1.0)


def test_agree_holds_through_a_flicker_and_switches_when_the_newest_k_agree():
    s = LabelSmoother(NAMES, windows=2, mode='agree')
    own = [0, 0, 1, 0, 2, 2, 2, 1, 1]
    got = [s.update(onehot(i), 0.5 * (t + 1)) for t, i in enumerate(own)]
    assert [d.label for d in got] == ['a', 'a', 'a', 'a', 'a', 'c', 'c', 'c', 'b']
    # the published score is the held class's mean over the last k windows
    assert got[4].score == pytest.approx((0.8 + 0.1) / 2)
    # action_started: the first window of the run that named the new decision
    assert [d.started for d in got] == [0.5] * 5 + [2.5] * 3 + [4.0]
    with pytest.raises(ValueError, match='smoothing_mode'):
        s.configure(mode='median')


def test_agree_believes_a_confident_window_at_once_and_waits_for_unsure_ones():
    s = LabelSmoother(NAMES, windows=3, mode='agree', switch_score=0.7)
    steps = [(0, 0.8), (1, 0.6), (1, 0.6), (0, 0.8), (2, 0.9), (1, 0.5), (1, 0.5), (1, 0.5)]
    got = [s.update(onehot(i, p), 0.25 * (t + 1)) for t, (i, p) in enumerate(steps)]
    # b at 0.6 (< 0.7) twice is not enough for k = 3; c at 0.9 is believed alone;
    # b at 0.5 needs all three newest windows
    assert [d.label for d in got] == ['a', 'a', 'a', 'a', 'c', 'c', 'c', 'b']
    assert got[4].started == pytest.approx(1.25)
    # 1 = off: the same windows under agreement only never publish c
    off = LabelSmoother(NAMES, windows=3, mode='agree')
    assert 'c' not in [off.update(onehot(i, p), 0.25 * (t + 1)).label
                       for t, (i, p) in enumerate(steps)]
    assert 'switch_score' in check_settings(3, 0.0, 'unknown', 'agree', 1.5)
    with pytest.raises(ValueError, match='switch_score'):
        s.configure(switch_score=-0.1)
    assert s.switch_score == 0.7


def test_action_started_for_the_mean_and_after_a_reset():
    s = LabelSmoother(NAMES, windows=2)
    got = [s.update(onehot(i), float(t)) for t, i in enumerate([0, 0, 1, 1, 1])]
    # b outweighs a in the mean at t=3; its run of own labels began at t=2
    assert [d.label for d in got] == ['a', 'a', 'a', 'b', 'b']
    assert [d.started for d in got] == [0.0, 0.0, 0.0, 2.0, 2.0]
    s.reset()
    assert s.update(onehot(1), 10.0).started == 10.0


def test_each_decision_names_its_stream_so_followers_restart_with_the_history():
    s = LabelSmoother(NAMES, mode='task')
    first, same = s.update(onehot(0), 1.0), s.update(onehot(0), 1.25)
    back = s.update(onehot(0), 0.5)  # stamps went back: a new stream (a bag loop)
    s.reset()
    after_reset = s.update(onehot(0), 2.0)
    assert first.stream == same.stream
    assert len({first.stream, back.stream, after_reset.stream}) == 3
