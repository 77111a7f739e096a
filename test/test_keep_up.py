"""Goal 'say when the CPU cannot keep up': the windows level, its keys, and the one log line."""

import pytest
from skobj_ros.core.diagnostics import (Diagnostics, keep_up_advice, KEEP_UP_MIN_SAMPLES,
                                        KeepUpCheck, OK, WARN)
from skobj_ros.core.inputs import NodeState


def windows_status(window_ms, stride_sec, samples=20):
    diag = Diagnostics('r', now=0.0)
    for _ in range(samples):
        diag.record_window(window_ms, window_ms + 5.0)
    state = NodeState(received={'skeletons': 30}, rejected={}, skipped={}, windows=samples,
                      skeleton_age=0.1, object_age=0.1, stride_sec=stride_sec)
    return {s.name: s for s in diag.report(1.0, state)}['r: windows']


def test_windows_warn_when_the_median_window_exceeds_the_stride():
    slow = windows_status(window_ms=430.0, stride_sec=0.2)
    assert slow.level == WARN
    assert 'cannot keep up' in slow.message and '430 ms' in slow.message
    v = dict(slow.values)
    assert float(v['window_ms_p50']) == pytest.approx(430.0)
    assert float(v['stride_sec']) == pytest.approx(0.2)
    fast = windows_status(window_ms=90.0, stride_sec=0.2)
    assert fast.level == OK
    assert float(dict(fast.values)['window_ms_p50']) == pytest.approx(90.0)


def test_a_few_slow_warm_up_windows_do_not_warn():
    assert windows_status(window_ms=900.0, stride_sec=0.2,
                          samples=KEEP_UP_MIN_SAMPLES - 1).level == OK


def test_no_window_yet_reports_never():
    diag = Diagnostics('r', now=0.0)
    state = NodeState(received={}, rejected={}, skipped={}, windows=0, skeleton_age=0.1,
                      stride_sec=0.5)
    status = {s.name: s for s in diag.report(1.0, state)}['r: windows']
    assert dict(status.values)['window_ms_p50'] == 'never'


def test_keep_up_check_says_it_once_per_stride_with_numbers_and_advice():
    check = KeepUpCheck()
    assert check.check(100.0, 0.2, samples=20) is None
    line = check.check(430.0, 0.2, samples=20, num_threads=1, cameras=3)
    assert line is not None
    for part in ('430 ms', '200 ms', 'stride_sec', '>= 0.52', 'bundled', '2D-CNN',
                 'num_threads (now 1)', '3 cameras'):
        assert part in line, (part, line)
    assert check.check(440.0, 0.2, samples=21) is None  # said once
    assert check.check(900.0, 0.5, samples=22) is not None  # a new stride: said again
    assert check.check(900.0, 0.5, samples=23) is None


def test_advice_never_suggests_a_shorter_stride():
    assert '>= 1.00' in keep_up_advice(300.0, 1.0)
