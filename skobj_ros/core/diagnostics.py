"""
The recognizer's health report, ready to become a diagnostic_msgs/DiagnosticArray.

An operator watching ``/diagnostics`` (rqt_runtime_monitor, the diagnostic
aggregator) must see at a glance whether the recognizer gets usable input,
keeps up with its stride and still sees objects, without reading logs.  This
module turns the node's counters and timings into four statuses, named
``<node>: inputs``, ``<node>: windows``, ``<node>: inference`` and
``<node>: objects``; :func:`parameters_status` adds the fifth,
``<node>: parameters``.  It imports nothing from ROS, so the levels and
thresholds are unit-tested without a node; the node only copies the result
into messages.

Rates and ratios are computed over the period since the previous report
(about one second), so a level reflects what is happening now, while the
totals since start are reported alongside.  Levels (see :class:`Thresholds`):

* ``inputs``: ERROR when at least ``reject_error_ratio`` of a topic's
  messages in the period were rejected (a producer with a broken schema);
  WARN when at least ``reject_warn_ratio`` were, or when no skeleton message
  was accepted for ``input_timeout_sec`` (nothing to recognize).
* ``windows``: ERROR when a window failed in the period; WARN when the
  median time per window (``window_ms_p50``, encode + classify, all cameras
  of a tick together) exceeds the stride (the CPU cannot keep up: see
  :class:`KeepUpCheck` for the one log line that says what to change), when
  at least ``busy_warn_ratio`` of the stride ticks were skipped because
  inference was still busy, or when skeletons arrived but no window had
  ``min_frames``.
* ``inference``: WARN when the p95 time per window exceeds the stride (the
  node cannot keep up and skips ticks).
* ``objects``: WARN while the object stream is silent (recognition runs on
  skeletons only); OK when objects flow or the model does not use them.
"""

from dataclasses import dataclass, field
import math
import threading
from typing import Any, List, Optional, Sequence, Tuple

import numpy as np
from skobj_ros.core.inputs import NodeState, stream_silent

#: diagnostic_msgs/DiagnosticStatus levels.
OK, WARN, ERROR, STALE = 0, 1, 2, 3


@dataclass(frozen=True)
class Thresholds:
    """Where the levels switch; the defaults are the documented ones (README, Diagnostics)."""

    #: Share of a topic's messages rejected in the period that gives WARN.
    reject_warn_ratio: float = 0.01
    #: Share of a topic's messages rejected in the period that gives ERROR.
    reject_error_ratio: float = 0.5
    #: No accepted skeleton message for this long gives WARN on ``inputs``.
    input_timeout_sec: float = 2.0
    #: Share of stride ticks skipped as ``busy`` in the period that gives WARN.
    busy_warn_ratio: float = 0.5


#: Samples a median needs before it may say the CPU cannot keep up (one slow warm-up
#: window or a load spike must not).
KEEP_UP_MIN_SAMPLES = 5


def cannot_keep_up(window_ms_p50: Optional[float], stride_sec: float, samples: Any) -> bool:
    """Return whether a median window time of ``window_ms_p50`` misses the stride."""
    return (window_ms_p50 is not None and samples >= KEEP_UP_MIN_SAMPLES
            and window_ms_p50 > 1e3 * stride_sec)


def keep_up_advice(window_ms_p50: float, stride_sec: float, num_threads: int = 0,
                   cameras: int = 1) -> str:
    """
    Return the one line that says the CPU cannot keep up, with the numbers and what to change.

    The three ways out, in the order an operator can apply them: a longer
    stride (the smallest one the measured time fits, with 20 % headroom),
    a smaller model (the bundled PC3D, or the 2D-CNN model type), and more
    torch threads if cores are free (``num_threads``, 0 = one per core).
    """
    need = max(stride_sec, 1.2 * window_ms_p50 / 1e3)
    per = f' for {cameras} cameras' if cameras > 1 else ''
    threads = f'num_threads (now {num_threads or "one per core"})'
    return (f'the CPU cannot keep up: a window takes {window_ms_p50:.0f} ms (median){per}, '
            f'more than the stride of {1e3 * stride_sec:.0f} ms, so ticks are skipped; '
            f'raise stride_sec to >= {need:.2f}, use a smaller model (the bundled PC3D or the '
            f'2D-CNN), or give inference more cores with {threads}')


class KeepUpCheck:
    """
    Says once (per stride setting) that the measured window time exceeds the stride.

    The node feeds it the window-time median after every window; the first
    time the median misses the stride it returns the log line
    (:func:`keep_up_advice`), afterwards None, until ``stride_sec`` changes.
    """

    def __init__(self) -> None:
        self._said_for: Optional[float] = None

    def check(self, window_ms_p50: Optional[float], stride_sec: float, samples: Any,
              num_threads: int = 0, cameras: int = 1) -> Optional[str]:
        """Return the log line the first time the CPU falls behind this stride, else None."""
        if window_ms_p50 is None or not cannot_keep_up(window_ms_p50, stride_sec, samples):
            return None
        if self._said_for == stride_sec:
            return None
        self._said_for = stride_sec
        return keep_up_advice(window_ms_p50, stride_sec, num_threads, cameras)


class RingBuffer:
    """
    The last ``size`` samples of a timing, for percentiles in bounded memory.

    Written by the inference thread and read by the diagnostics timer, hence
    the lock; both sides hold it for microseconds.
    """

    def __init__(self, size: Any = 200) -> None:
        if size < 1:
            raise ValueError(f'size must be >= 1, got {size!r}')
        self._values = np.zeros(int(size), np.float64)
        self._count = 0
        self._lock = threading.Lock()

    @property
    def size(self) -> Any:
        """Return the capacity (samples kept)."""
        return self._values.size

    def __len__(self) -> Any:
        return min(self._count, self._values.size)

    def add(self, value: Any) -> None:
        """Record one sample, overwriting the oldest once full."""
        with self._lock:
            self._values[self._count % self._values.size] = value
            self._count += 1

    def percentiles(self, qs: Any = (50.0, 95.0)) -> Optional[List[Any]]:
        """Return the ``qs`` percentiles of the samples held, or None when there are none."""
        with self._lock:
            n = min(self._count, self._values.size)
            if n == 0:
                return None
            held = self._values[:n].copy()
        return [float(v) for v in np.percentile(held, qs)]


@dataclass
class Status:
    """One DiagnosticStatus: level, component name, one-line message, key/value strings."""

    level: int
    name: str
    message: str
    values: list  # [(key, value str)]


def _fmt(value: Any) -> Any:
    if value is None:
        return 'never'
    if isinstance(value, float):
        return f'{value:.3f}' if math.isfinite(value) else str(value)
    return str(value)


def _delta(now: Any, before: Any, key: str) -> Any:
    return now.get(key, 0) - before.get(key, 0)


def topic_inputs(topics: Sequence[str], state: Any, before: Any, dt: float,
                 thresholds: Any) -> Tuple[Any, Any, Any]:
    """
    Return ``(level, problems, values)`` for the input topics of any node.

    ``state`` and ``before`` have ``received`` (topic -> accepted) and
    ``rejected`` ((topic, reason) -> count) dicts; the level follows the
    rejected share of each topic's messages in the period (see
    :class:`Thresholds`), so every node of the package judges its inputs alike.
    """
    level, problems, values = OK, [], []
    for topic in topics:
        got = _delta(state.received, before.received, topic)
        bad = sum(n - before.rejected.get(key, 0) for key, n in state.rejected.items()
                  if key[0] == topic)
        total_bad = sum(n for key, n in state.rejected.items() if key[0] == topic)
        values += [(f'{topic}_received', _fmt(state.received.get(topic, 0))),
                   (f'{topic}_hz', _fmt(got / dt)),
                   (f'{topic}_rejected', _fmt(total_bad)),
                   (f'{topic}_rejected_hz', _fmt(bad / dt))]
        ratio = bad / (got + bad) if got + bad else 0.0
        if ratio >= thresholds.reject_error_ratio:
            level = max(level, ERROR)
            problems.append(f'{100 * ratio:.0f}% of {topic} messages rejected')
        elif ratio >= thresholds.reject_warn_ratio:
            level = max(level, WARN)
            problems.append(f'{100 * ratio:.0f}% of {topic} messages rejected')
    return level, problems, values


class Diagnostics:
    """
    Turns successive :class:`~skobj_ros.core.inputs.NodeState` copies into statuses.

    It keeps the previous copy so each report speaks about the last period;
    ``inference`` and ``latency`` are ring buffers the node fills per window
    (milliseconds: encode + classify, and newest frame arrival to publish).
    """

    def __init__(self, prefix: str, now: float, thresholds: Any = None,
                 samples: int = 200) -> None:
        self.prefix = prefix
        self.thresholds = thresholds or Thresholds()
        self.inference = RingBuffer(samples)
        self.latency = RingBuffer(samples)
        self._keep_up = KeepUpCheck()
        self._before = None
        self._before_time = float(now)

    def record_window(self, inference_ms: float, latency_ms: float) -> None:
        """Record the timings of one classified window (any thread)."""
        self.inference.add(inference_ms)
        self.latency.add(latency_ms)

    def keep_up_line(self, stride_sec: float, num_threads: int = 0,
                     cameras: int = 1) -> Any:
        """Return the log line the first time the median window misses the stride, else None."""
        p50 = self.inference.percentiles((50.0,))
        return self._keep_up.check(p50[0] if p50 else None, stride_sec, len(self.inference),
                                   num_threads, cameras)

    def report(self, now: float, state: Any) -> Any:
        """Return the four statuses for the period since the previous report."""
        before = self._before or NodeState(received={}, rejected={}, skipped={}, windows=0)
        dt = max(float(now) - self._before_time, 1e-9)
        statuses = [self._inputs(state, before, dt), self._windows(state, before, dt),
                    self._inference(state), self._objects(state, before, dt)]
        self._before, self._before_time = state, float(now)
        return statuses

    def _name(self, component: Any) -> str:
        return f'{self.prefix}: {component}'

    # -- components ------------------------------------------------------------------------------
    def _inputs(self, state: Any, before: Any, dt: float) -> Any:
        t = self.thresholds
        level, problems, values = topic_inputs(('skeletons', 'objects'), state, before, dt, t)
        values.append(('skeleton_age_s', _fmt(state.skeleton_age)))
        for (topic, reason), n in sorted(state.rejected.items()):
            values.append((f'rejected/{topic}/{reason}', _fmt(n)))
        if state.skeleton_age is None or state.skeleton_age > t.input_timeout_sec:
            level = max(level, WARN)
            problems.append('no skeleton messages' if state.skeleton_age is None else
                            f'no skeleton message for {state.skeleton_age:.1f} s')
        message = '; '.join(problems) if problems else 'receiving'
        return Status(level, self._name('inputs'), message, values)

    def _windows(self, state: Any, before: Any, dt: float) -> Any:
        t = self.thresholds
        ran = state.windows - before.windows
        skipped = {reason: _delta(state.skipped, before.skipped, reason)
                   for reason in state.skipped}
        ticks = ran + sum(skipped.values())
        times = self.inference.percentiles((50.0,))
        p50 = times[0] if times else None
        values = [('windows_run', _fmt(state.windows)), ('windows_hz', _fmt(ran / dt)),
                  ('stride_sec', _fmt(state.stride_sec)), ('window_sec', _fmt(state.window_sec)),
                  ('window_ms_p50', _fmt(p50)), ('min_frames', _fmt(state.min_frames))]
        values += [(f'skipped/{reason}', _fmt(n)) for reason, n in sorted(state.skipped.items())]
        values += [(f'resets/{key}', _fmt(n)) for key, n in sorted(state.resets.items())]
        level, problems = OK, []
        if skipped.get('error', 0):
            level = ERROR
            problems.append(f'{skipped["error"]} window(s) failed (see log)')
        if cannot_keep_up(p50, state.stride_sec, len(self.inference)):
            level = max(level, WARN)
            problems.append(f'CPU cannot keep up: {p50:.0f} ms per window (median) > stride '
                            f'{1e3 * state.stride_sec:.0f} ms')
        busy = skipped.get('busy', 0)
        if ticks and busy / ticks >= t.busy_warn_ratio:
            level = max(level, WARN)
            problems.append(f'inference slower than the stride: {busy} of {ticks} ticks skipped')
        fresh = _delta(state.received, before.received, 'skeletons')
        if fresh and not ran and skipped.get('too_few_frames', 0):
            level = max(level, WARN)
            problems.append(f'skeletons arrive but windows have fewer than '
                            f'{state.min_frames} frames')
        if problems:
            message = '; '.join(problems)
        elif ran:
            message = f'{ran / dt:.1f} windows/s'
        else:
            message = 'idle (no fresh skeletons)'
        return Status(level, self._name('windows'), message, values)

    def _inference(self, state: Any) -> Any:
        times = self.inference.percentiles()
        lat = self.latency.percentiles()
        values = [('samples', _fmt(len(self.inference))),
                  ('inference_ms_p50', _fmt(times and times[0])),
                  ('inference_ms_p95', _fmt(times and times[1])),
                  ('latency_ms_p50', _fmt(lat and lat[0])),
                  ('latency_ms_p95', _fmt(lat and lat[1]))]
        if times is None:
            return Status(OK, self._name('inference'), 'no window classified yet', values)
        budget = 1e3 * state.stride_sec
        if times[1] > budget:
            return Status(WARN, self._name('inference'),
                          f'p95 {times[1]:.0f} ms per window exceeds the stride '
                          f'({budget:.0f} ms): ticks are skipped', values)
        return Status(OK, self._name('inference'),
                      f'p50 {times[0]:.0f} ms, p95 {times[1]:.0f} ms per window', values)

    def _objects(self, state: Any, before: Any, dt: float) -> Any:
        got = _delta(state.received, before.received, 'objects')
        values = [('objects_hz', _fmt(got / dt)), ('object_age_s', _fmt(state.object_age)),
                  ('silent_episodes', _fmt(state.silent_episodes)),
                  ('object_timeout_sec', _fmt(state.object_timeout_sec)),
                  ('object_mode', state.object_mode)]
        if not state.objects_used:
            return Status(OK, self._name('objects'), 'model uses skeletons only',
                          [('status', 'unused')] + values)
        if state.objects_silent or stream_silent(state.object_age, state.object_timeout_sec):
            since = ('no object message yet' if state.object_age is None
                     else f'no object message for {state.object_age:.1f} s')
            return Status(WARN, self._name('objects'),
                          f'object stream silent ({since}): recognizing from skeletons only',
                          [('status', 'silent')] + values)
        return Status(OK, self._name('objects'), f'receiving {got / dt:.1f} Hz',
                      [('status', 'ok')] + values)


# -- mask_centers ---------------------------------------------------------------------------------
@dataclass
class CentersState:
    """A copy of the mask_centers node's counters at one instant."""

    received: dict  # topic -> accepted messages ('masks', 'mask_scores')
    rejected: dict  # (topic, reason) -> rejected messages
    published: int = 0  # object clouds published
    instances: int = 0  # instances published in total
    dropped: dict = field(default_factory=dict)  # reason -> instances / pixels not published
    unpaired: dict = field(default_factory=dict)  # 'no_scores' / 'no_mask' -> count
    mask_age: Optional[float] = None  # seconds since the last accepted mask
    budget_ms: Optional[float] = None  # time per mask that keeps up with the input rate


class CentersDiagnostics:
    """
    The mask_centers node's health: ``<node>: inputs`` and ``<node>: objects``.

    ``inputs`` judges the mask and score topics as the recognizer judges its
    clouds (:func:`topic_inputs`), and warns when no mask came for
    ``input_timeout_sec``; ``objects`` reports publish rate, instances per
    mask, drops by reason and the time per mask (``processing``, ms), warned
    when its p95 exceeds the period masks arrive at (the node would queue).
    """

    def __init__(self, prefix: str, now: float, thresholds: Any = None,
                 samples: int = 200) -> None:
        self.prefix = prefix
        self.thresholds = thresholds or Thresholds()
        self.processing = RingBuffer(samples)
        self._before = None
        self._before_time = float(now)

    def report(self, now: float, state: Any) -> List[Any]:
        """Return the two statuses for the period since the previous report."""
        before = self._before or CentersState(received={}, rejected={})
        dt = max(float(now) - self._before_time, 1e-9)
        t = self.thresholds
        level, problems, values = topic_inputs(('masks', 'mask_scores'), state, before, dt, t)
        values.append(('mask_age_s', _fmt(state.mask_age)))
        values += [(f'rejected/{topic}/{reason}', _fmt(n))
                   for (topic, reason), n in sorted(state.rejected.items())]
        if state.mask_age is None or state.mask_age > t.input_timeout_sec:
            level = max(level, WARN)
            problems.append('no mask messages' if state.mask_age is None else
                            f'no mask message for {state.mask_age:.1f} s')
        inputs = Status(level, f'{self.prefix}: inputs',
                        '; '.join(problems) if problems else 'receiving', values)

        sent = state.published - before.published
        found = state.instances - before.instances
        times = self.processing.percentiles()
        values = [('published', _fmt(state.published)), ('published_hz', _fmt(sent / dt)),
                  ('instances_per_mask', _fmt(found / sent if sent else 0.0)),
                  ('processing_ms_p50', _fmt(times and times[0])),
                  ('processing_ms_p95', _fmt(times and times[1]))]
        values += [(f'dropped/{k}', _fmt(v)) for k, v in sorted(state.dropped.items())]
        values += [(f'unpaired/{k}', _fmt(v)) for k, v in sorted(state.unpaired.items())]
        level, message = OK, (f'{sent / dt:.1f} clouds/s, {found / sent:.1f} objects each'
                              if sent else 'idle (no masks)')
        if times and state.budget_ms and times[1] > state.budget_ms:
            level = WARN
            message = (f'p95 {times[1]:.1f} ms per mask exceeds the input period '
                       f'({state.budget_ms:.1f} ms): masks queue')
        self._before, self._before_time = state, float(now)
        return [inputs, Status(level, f'{self.prefix}: objects', message, values)]


def parameters_status(prefix: str, unknown: Any) -> Any:
    """
    Return the ``<node>: parameters`` status: WARN while start-up overrides named no parameter.

    ``unknown`` is the node's list of lines from start-up (one per override
    it does not declare, with the nearest declared name); they stay in the
    report so a typo in a launch file is seen where the node's health is.
    """
    if not unknown:
        return Status(OK, f'{prefix}: parameters', 'every override names a parameter',
                      [('unknown', '')])
    names = [line.split("'")[1] for line in unknown]
    return Status(WARN, f'{prefix}: parameters',
                  f'{len(unknown)} override(s) ignored: ' + '; '.join(unknown),
                  [('unknown', ','.join(names))])
