"""
The recognizer node's ROS-free parts, built together and changed together.

``configure`` builds one :class:`Runtime` from the parameters: every
camera's recognizer (:func:`~skobj_ros.core.cameras.build_cameras`), the
scheduler that cuts their windows, the input monitor and the health report,
all sharing one lock. A runtime parameter change is checked with
:func:`check_core_changes` and applied with :meth:`Runtime.apply`. The node
keeps the topics, timers, services and publishing.
"""

from dataclasses import fields
import threading
from typing import Any, Dict, Optional

from skobj_ros.core.cameras import build_cameras
from skobj_ros.core.diagnostics import Diagnostics, parameters_status
from skobj_ros.core.inputs import InputMonitor
from skobj_ros.core.params import coerce
from skobj_ros.core.recognizer import NO_MODEL_HELP, RecognizerConfig
from skobj_ros.core.scheduler import Scheduler

#: Parameters that map one-to-one onto RecognizerConfig fields.
CORE_PARAMS = tuple(f.name for f in fields(RecognizerConfig))


def core_changes(values: Any) -> Dict[str, Any]:
    """Return those of ``values`` (name -> value) that are RecognizerConfig fields, coerced."""
    return {name: coerce(name, value) for name, value in values.items() if name in CORE_PARAMS}


def check_core_changes(current: Any, values: Any) -> None:
    """Raise ValueError when ``values`` (name -> value) with ``current`` make no valid config."""
    changes = core_changes(values)
    if changes:
        RecognizerConfig(**{**current, **changes}).validate()


class Runtime:
    """
    The cameras, scheduler, input monitor and health report of one configure.

    ``worker`` (an :class:`~skobj_ros.core.worker.InferenceWorker`) runs the
    model work where torch must run and takes the windows cut; ``clock()``
    is the steady clock the health report starts from once the model is
    built. Raises ValueError of one line
    (:func:`~skobj_ros.core.cameras.build_cameras`).
    """

    def __init__(self, params: Any, worker: Any, sim_time: Any, name: str, clock: Any,
                 no_model: Any = NO_MODEL_HELP) -> None:
        #: Every camera's recognizer (one, unnamed, without ``cameras``); ``core`` is the
        #: first camera's, whose settings, model and backend they all share.
        self.cams, self.warmup_ms = build_cameras(params, no_model, worker.call)
        self.worker = worker
        self.core, self.lock = self.cams.first, threading.Lock()
        # Several cameras: the tick cuts every camera's window, and they go out together in
        # one batch (no early cut of one camera's window).
        self.scheduler = Scheduler(self.cams if self.cams.multi else self.core, self.lock,
                                   sim_time=sim_time,
                                   early_cut=params['early_cut'] and not self.cams.multi)
        # A fresh configure starts a fresh count and health report.
        self.inputs = InputMonitor(self.cams.cores, self.lock)
        self.started = clock()
        self.diagnostics = Diagnostics(name, now=self.started)

    def receive(self, kind: str, msg: Any, camera: str, received: Any, now: float = 0.0,
                max_ahead: float = 0.0) -> Any:
        """Hand one cloud to :meth:`InputMonitor.receive`; return its Arrival."""
        got = self.inputs.receive(kind, msg, camera, received=received, max_ahead=max_ahead,
                                  now=now)
        if got.accepted and kind == 'skeletons':
            self.scheduler.frame_arrived(got.frame.received)
        return got

    def tick(self, clock: Any) -> None:
        """Cut the tick's window and hand it to the worker if the scheduler says so; count it."""
        snap, why = self.scheduler.tick(clock, self.worker.idle(), self.inputs.objects_expected)
        if snap is not None:
            self.worker.submit(snap)  # several cameras: their windows, one batch
        # Several cameras: those without a window this tick count too.
        self.inputs.count_tick(snap, why, self.cams.last_skipped)

    def cut_early(self, wait: float) -> None:
        """Hand the next tick's window to the worker now if its frames are all in."""
        snap = self.scheduler.cut_early(wait, self.worker.idle(), self.inputs.objects_expected)
        if snap is not None:
            self.worker.submit(snap)

    def apply(self, values: Any, early_cut: Any, sim_time: Any) -> Any:
        """Apply accepted parameter changes; return those that changed the cores' fields."""
        self.scheduler.early_cut = early_cut
        self.scheduler.sim_time = sim_time
        changes = {name: value for name, value in values.items() if name in CORE_PARAMS}
        if changes:
            with self.lock:
                self.cams.reconfigure(**changes)
        return changes

    def record_windows(self, count: int, run_ms: Any, latency_ms: float) -> None:
        """Count ``count`` published windows and their times for the health report."""
        self.inputs.count_windows(count)
        self.diagnostics.record_window(run_ms, latency_ms)

    def keep_up_line(self, num_threads: int) -> Any:
        """Return the line the first time the median window misses the stride, else None."""
        return self.diagnostics.keep_up_line(self.core.config.stride_sec, num_threads,
                                             len(self.cams.names))

    def object_silence_line(self, now: float, timeout: float) -> Optional[str]:
        """Return the warning when a silent-object episode starts now, else None."""
        if self.inputs.check_objects(now, timeout):
            return (f'object stream silent for more than {timeout} s: '
                    'recognizing from skeletons only until objects come back')
        return None

    def silent_inputs(self, now: float, warn_sec: float) -> Any:
        """Return the cameras whose inputs went silent for ``warn_sec`` just now (warn once)."""
        return self.inputs.check_inputs(now, warn_sec, self.started)

    def health(self, now: float, object_timeout_sec: float, unknown_parameters: Any = ()) -> Any:
        """Return the /diagnostics statuses for the period since the previous report."""
        statuses = self.diagnostics.report(now, self.inputs.state(now, object_timeout_sec))
        statuses.append(parameters_status(self.diagnostics.prefix, unknown_parameters))
        return statuses
