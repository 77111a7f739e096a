"""
When a window is cut: the stride grid, sim-time ticks, early cuts and busy skips.

The node's stride timer and its subscriptions call this class and do what
it answers; it holds no ROS object (times are plain seconds), so every rule
below is unit-tested without rclpy (``test/test_scheduler.py``).

- Live, a tick cuts the window every ``stride_sec`` of the ROS clock, and
  an *early cut* may send the tick's window out as soon as its last frame
  (with its objects) is in; the tick then passes.
- [bags] Under sim time the tick's *grid point* (a multiple of the stride,
  however late the callback runs) cuts the window, as infer-bag does (see
  ``Recognizer.snapshot``). The timer runs :data:`SIM_SUBTICKS` times per
  stride and each grid point is cut once, so ticks stay on the grid after a
  backwards clock jump (bag loop), where rclpy re-arms the timer one period
  after the jump, off the grid.
- [bags] A grid point is cut once its inputs are in: the clock and the
  frames come on different topics, and a loaded machine runs the tick
  that sees the clock pass a grid point before the callbacks of the frames
  stamped just before it. So the cut waits until every stream that is
  flowing (skeletons, and objects when expected) has a message stamped
  after the grid point, or until :data:`SIM_INPUT_WAIT` of a stride of sim
  time has passed (a stream that stops). Each topic arrives in order, so a
  later stamp means the window is complete, and the window is the one
  infer-bag cuts, however the machine is loaded. After the clock jumps
  back, stamps of the previous pass do not count.
- A tick that finds the inference thread busy is skipped (``busy``): a
  window is never cut only to be dropped.
"""

import math
import threading
from typing import Any, List, Optional

#: [bags] Timer callbacks per stride under sim time (each grid point is still cut once).
SIM_SUBTICKS = 10

#: [bags] The longest a grid point waits for its inputs, as a fraction of the stride (sim time).
SIM_INPUT_WAIT = 0.5

#: An early cut happens when the next tick is due within this many frame periods.
EARLY_CUT_PERIODS = 1.1


class Scheduler:
    """
    Decide, for one :class:`~skobj_ros.core.recognizer.Recognizer`, when its window is cut.

    ``lock`` guards the recognizer against the thread that changes its
    settings; the snapshot is taken under it. ``sim_time`` and
    ``early_cut`` may be changed at any time (runtime parameters).
    """

    def __init__(self, recognizer: Any, lock: Any = None, sim_time: bool = False,
                 early_cut: bool = True) -> None:
        self.recognizer = recognizer
        self.lock = lock or threading.Lock()
        self.sim_time = sim_time
        self.early_cut = early_cut
        #: Smoothed period of skeleton arrivals on the steady clock (s), None until two came.
        self.frame_period = None
        #: True between an early cut and the tick whose window it took.
        self.early_pending = False
        self._sim_tick = None  # the grid point last cut under sim time
        self._sim_pending = None  # the grid point waiting for its inputs under sim time
        self._clock = None  # the sim-time clock of the last tick
        self._stale = None  # the newest input stamps when the clock last jumped back
        self._last_arrival = None

    def tick_period(self, stride_sec: Optional[float] = None) -> Any:
        """[bags] Return the stride timer's period: finer under sim time (see module doc)."""
        stride = self.recognizer.config.stride_sec if stride_sec is None else stride_sec
        return stride / SIM_SUBTICKS if self.sim_time else stride

    def restart(self) -> None:
        """Forget the tick state (when the timer starts again after being stopped)."""
        self.early_pending = False
        self._sim_tick = self._sim_pending = self._clock = self._stale = None

    def frame_arrived(self, received: Any) -> None:
        """Update the frame period estimate with one skeleton arrival (steady seconds)."""
        last, self._last_arrival = self._last_arrival, received
        if last is not None and 0.0 < received - last < 1.0:
            period = self.frame_period or received - last
            self.frame_period = 0.9 * period + 0.1 * (received - last)

    def tick(self, clock_sec: Any, idle: Any, objects_expected: bool = True) -> Any:
        """
        Handle one stride timer callback at ROS-clock time ``clock_sec``.

        ``idle`` says whether the inference thread is free. Return
        ``(snapshot, None)`` to submit, ``(None, reason)`` for a skip to count
        (``busy``, or the recognizer's reason), or ``(None, None)`` when the
        tick passes without counting (a sim-time sub-tick on a grid point
        already cut or still waiting for its inputs, or the tick whose window
        an early cut took).
        """
        now = None
        if self.sim_time:
            stride = self.recognizer.config.stride_sec
            newest = self._newest_stamps()
            if self._clock is not None and clock_sec < self._clock - 1e-9:
                self._stale = newest  # the clock jumped back (bag loop)
            elif self._stale:  # a stream is fresh again from its first message after the jump
                self._stale = [tuple(old if old == stamp else None
                                     for stamp, old in zip(stamps, before))
                               for stamps, before in zip(newest, self._stale)]
            self._clock = clock_sec
            grid = math.floor(clock_sec / stride + 1e-6) * stride
            if grid != self._sim_tick:
                self._sim_pending = grid  # a newer grid point replaces one never cut
            if self._sim_pending is None or not (
                    clock_sec >= self._sim_pending + SIM_INPUT_WAIT * stride
                    or self._inputs_past(self._sim_pending, newest, objects_expected)):
                return None, None
            now, self._sim_tick, self._sim_pending = self._sim_pending, self._sim_pending, None
        elif self.early_pending:
            self.early_pending = False  # this tick's window went out already
            return None, None
        if not idle:
            return None, 'busy'
        with self.lock:
            return self.recognizer.snapshot(now)

    def _newest_stamps(self) -> List[Any]:
        """[bags] Return the newest skeleton and object stamp of every camera, in one order."""
        cores = getattr(self.recognizer, 'cores', None)
        return [(core.window.newest_stamp, core.sync.newest_stamp)
                for core in (cores.values() if cores else [self.recognizer])]

    def _inputs_past(self, grid: Any, newest: Any, objects_expected: Any) -> bool:
        """[bags] Return whether no flowing stream (``newest`` stamps) can bring one <= grid."""
        stride = self.recognizer.config.stride_sec
        stale = self._stale or [(None, None)] * len(newest)
        for stamps, before in zip(newest, stale):
            for stamp, old in list(zip(stamps, before))[:2 if objects_expected else 1]:
                # Flowing (a message within a stride before the grid point) and not past it,
                # or not one message since the clock jumped back (the bag's previous pass,
                # before the new pass's first frames reset the buffers): its next one is due.
                if stamp is not None and (grid - stride < stamp <= grid + 1e-9 or stamp == old):
                    return False
        return True

    def cut_early(self, until_tick_sec: Any, idle: Any, objects_expected: bool = True) -> Any:
        """
        Return the next tick's window if it can go out now (live only), else None.

        A tick comes at a random phase to the frames: on average half a frame
        period (up to a whole one) after the newest frame arrived, which is
        added to every result's latency. When the next tick is due within
        about one frame period (:data:`EARLY_CUT_PERIODS` estimated periods of
        skeleton arrivals: frames that come just after the ticks must count
        too, jitter and all) and the newest frame has its objects (or none
        are ``objects_expected``), the tick would cut this window, or one
        frame more, so it is cut now and the tick passes; a frame that still
        beats the tick goes to the next window. ``until_tick_sec`` is the
        time to the next tick (None if unknown; <= 0 when overdue: that tick
        is about to run and cuts itself).
        """
        period = self.frame_period
        if (not self.early_cut or self.early_pending or not period or not idle
                or self.sim_time or until_tick_sec is None
                or not 0 < until_tick_sec < EARLY_CUT_PERIODS * period):
            return None
        core = self.recognizer
        with self.lock:
            if objects_expected:
                newest = core.window.newest_stamp
                objects = core.sync.newest_stamp
                # The objects of the newest frame, not of the one before (the slop may be
                # wider than a frame period).
                near = min(core.config.sync_slop, 0.5 * period)
                if newest is None or objects is None or objects < newest - near:
                    return None
            snap, _ = core.snapshot()
        if snap is not None:  # else the tick cuts (or skips, and says why) as usual
            self.early_pending = True
        return snap
