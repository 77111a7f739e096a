"""The window scheduler on its own (no rclpy): stride grid, sim-time ticks, early cuts, busy."""

from types import SimpleNamespace

import pytest
from skobj_ros.core.scheduler import EARLY_CUT_PERIODS, Scheduler, SIM_INPUT_WAIT, SIM_SUBTICKS


class FakeRecognizer:
    """Stands in for core.recognizer.Recognizer: records every snapshot asked for."""

    def __init__(self, stride_sec=0.5, sync_slop=0.05):
        self.config = SimpleNamespace(stride_sec=stride_sec, sync_slop=sync_slop)
        self.window = SimpleNamespace(newest_stamp=None)
        self.sync = SimpleNamespace(newest_stamp=None)
        self.calls = []
        self.why = None  # set to a reason string to make snapshot skip

    def snapshot(self, now=None):
        self.calls.append(now)
        if self.why:
            return None, self.why
        return f'snap{len(self.calls)}', None


def live(**kwargs):
    core = FakeRecognizer(**kwargs)
    sched = Scheduler(core, early_cut=True)
    for k in range(5):  # frames every 1/30 s on the steady clock
        sched.frame_arrived(100.0 + k / 30)
    return core, sched


def test_live_ticks_cut_at_the_stride_and_skip_when_busy():
    core = FakeRecognizer(stride_sec=0.25)
    sched = Scheduler(core)
    assert sched.tick_period() == 0.25
    assert sched.tick(10.0, idle=True) == ('snap1', None)
    assert core.calls == [None]  # live: the newest frames, whatever the clock says
    assert sched.tick(10.25, idle=False) == (None, 'busy')
    assert len(core.calls) == 1  # a busy tick never cuts a window only to drop it
    core.why = 'too_few_frames'
    assert sched.tick(10.5, idle=True) == (None, 'too_few_frames')


def test_sim_time_ticks_cut_each_grid_point_once_even_after_the_clock_jumps_back():
    core = FakeRecognizer(stride_sec=0.5)
    sched = Scheduler(core, sim_time=True)
    assert sched.tick_period() == pytest.approx(0.5 / SIM_SUBTICKS)
    cut = []
    for k in range(41):  # sub-ticks from t = 3.02 s to 5.02 s, late and off the grid
        snap, why = sched.tick(3.02 + k * 0.05, idle=True)
        assert why is None
        if snap:
            cut.append(core.calls[-1])
    assert cut == pytest.approx([3.0, 3.5, 4.0, 4.5, 5.0])
    snap, _ = sched.tick(1.26, idle=True)  # the bag loops: the clock goes back
    assert snap and core.calls[-1] == pytest.approx(1.0)
    assert sched.tick(1.27, idle=True) == (None, None)
    # A grid point that is a float away from a multiple still counts as that point.
    assert sched.tick(1.5 - 1e-9, idle=True)[0] and core.calls[-1] == pytest.approx(1.5)


def test_sim_time_grid_point_waits_until_its_frames_and_objects_are_in():
    core = FakeRecognizer(stride_sec=0.5)
    sched = Scheduler(core, sim_time=True)
    # The clock passed 2.5 but the frame stamped 2.48 is still in flight (a loaded machine runs
    # the tick first): cutting now would give a window one frame short of infer-bag's.
    core.window.newest_stamp, core.sync.newest_stamp = 2.44, 2.44
    assert sched.tick(2.52, idle=True) == (None, None) and core.calls == []
    core.window.newest_stamp = 2.52  # skeletons passed the grid point, objects not yet
    assert sched.tick(2.53, idle=True) == (None, None) and core.calls == []
    assert sched.tick(2.54, idle=True, objects_expected=False)[0] == 'snap1'
    assert core.calls == [pytest.approx(2.5)]  # the window still ends at the grid point
    assert sched.tick(2.55, idle=True) == (None, None)  # cut once
    # Objects expected: both streams must pass it.
    core.window.newest_stamp, core.sync.newest_stamp = 3.04, 2.96
    assert sched.tick(3.05, idle=True) == (None, None)
    core.sync.newest_stamp = 3.04
    assert sched.tick(3.06, idle=True)[0] and core.calls[-1] == pytest.approx(3.0)
    # A stream that stops holds the cut SIM_INPUT_WAIT of a stride at most; one silent for
    # over a stride does not hold it at all.
    core.window.newest_stamp = core.sync.newest_stamp = 3.48
    late = 3.5 + SIM_INPUT_WAIT * 0.5
    assert sched.tick(late - 0.01, idle=True) == (None, None)
    assert sched.tick(late, idle=True)[0] and core.calls[-1] == pytest.approx(3.5)
    assert sched.tick(4.01, idle=True)[0] and core.calls[-1] == pytest.approx(4.0)
    # The bag loops: until the new pass's first frames reset the buffers, their newest stamps
    # are the old pass's, and they do not count as past the grid point.
    core.window.newest_stamp = core.sync.newest_stamp = 4.2
    assert sched.tick(1.01, idle=True) == (None, None)
    assert sched.tick(1.011, idle=True) == (None, None)
    core.window.newest_stamp = core.sync.newest_stamp = 1.04
    assert sched.tick(1.02, idle=True)[0] and core.calls[-1] == pytest.approx(1.0)
    # A grid point never cut (the tick ran late) gives way to the newer one.
    core.window.newest_stamp = core.sync.newest_stamp = 1.48
    assert sched.tick(1.52, idle=True) == (None, None)
    core.window.newest_stamp = core.sync.newest_stamp = 2.04
    assert sched.tick(2.03, idle=True)[0] and core.calls[-1] == pytest.approx(2.0)
    # A busy worker: the grid point is spent and counted as busy.
    core.window.newest_stamp = core.sync.newest_stamp = 2.52
    assert sched.tick(2.53, idle=False) == (None, 'busy')
    assert sched.tick(2.54, idle=True) == (None, None)
    # Frames delivered far ahead of the clock are past its grid points (no jump back here).
    core.window.newest_stamp = core.sync.newest_stamp = 9.0
    assert sched.tick(3.01, idle=True)[0] and core.calls[-1] == pytest.approx(3.0)
    # ... as is the second pass's own 4.2, once the streams were fresh after the jump.
    core.window.newest_stamp = core.sync.newest_stamp = 4.2
    assert sched.tick(3.51, idle=True)[0] and core.calls[-1] == pytest.approx(3.5)


def test_frame_period_is_a_smoothed_estimate_that_ignores_gaps():
    sched = Scheduler(FakeRecognizer())
    assert sched.frame_period is None
    sched.frame_arrived(1.0)
    assert sched.frame_period is None
    sched.frame_arrived(1.1)
    assert sched.frame_period == pytest.approx(0.1)
    sched.frame_arrived(5.0)  # a gap of seconds is not a frame period
    assert sched.frame_period == pytest.approx(0.1)
    sched.frame_arrived(5.2)
    assert sched.frame_period == pytest.approx(0.9 * 0.1 + 0.1 * 0.2)


def test_early_cut_sends_the_window_when_its_last_frame_and_objects_are_in():
    core, sched = live()
    period = sched.frame_period
    core.window.newest_stamp = 7.0
    core.sync.newest_stamp = 6.9  # objects of an older frame only
    assert sched.cut_early(0.5 * period, idle=True) is None
    assert not sched.early_pending and core.calls == []
    core.sync.newest_stamp = 7.0
    assert sched.cut_early(EARLY_CUT_PERIODS * period * 1.01, idle=True) is None  # tick is far
    assert sched.cut_early(0.0, idle=True) is None  # overdue: the tick itself is about to cut
    assert sched.cut_early(None, idle=True) is None
    assert sched.cut_early(0.5 * period, idle=False) is None  # busy
    assert sched.cut_early(0.5 * period, idle=True) == 'snap1'
    assert sched.early_pending
    assert sched.cut_early(0.5 * period, idle=True) is None  # one early cut per tick
    assert sched.tick(10.0, idle=True) == (None, None)  # the tick whose window that was
    assert not sched.early_pending
    assert sched.tick(10.5, idle=True) == ('snap2', None)


def test_early_cut_needs_no_objects_when_none_are_expected_and_is_off_under_sim_time():
    core, sched = live()
    core.window.newest_stamp = 7.0  # no objects at all
    assert sched.cut_early(0.01, idle=True) is None
    assert sched.cut_early(0.01, idle=True, objects_expected=False) == 'snap1'
    sched.restart()
    assert not sched.early_pending
    sched.sim_time = True
    assert sched.cut_early(0.01, idle=True, objects_expected=False) is None
    sched.sim_time = False
    sched.early_cut = False  # the parameter
    assert sched.cut_early(0.01, idle=True, objects_expected=False) is None


def test_an_early_cut_that_finds_nothing_fresh_leaves_the_tick_to_cut():
    core, sched = live()
    core.window.newest_stamp = core.sync.newest_stamp = 7.0
    core.why = 'no_fresh_skeletons'
    assert sched.cut_early(0.01, idle=True) is None and not sched.early_pending
    assert sched.tick(10.0, idle=True) == (None, 'no_fresh_skeletons')  # counted as usual
