"""
Offline inference on a recorded bag: the node's core, fed straight from the file.

``infer-bag`` builds the :class:`~skobj_ros.core.recognizer.Recognizer` from the
same parameters the node declares and feeds it the bag's messages in
log-time order, as fast as the CPU allows.  It cuts windows the way the node
does under ``use_sim_time`` while ``replay --clock`` plays the same bag:

* ticks fall on the stride grid ``k * stride`` of bag time (the node floors
  its clock to that grid, and rclpy's sim-time timer fires on it);
* the tick at grid point ``g`` sees every message logged up to
  ``g + CLOCK_LAG_SEC``, because the replayer publishes each message that
  much bag time before its clock reaches it;
* ``snapshot(now=g)`` leaves out frames stamped after ``g``.

So replay-with-clock and infer-bag give the same windows, labels and scores,
except that infer-bag also cuts the tick after the last message (online the
clock stops there) and never skips a tick as ``busy``.

Ground truth
------------
A bag may carry a ``std_msgs/String`` topic (by default the one whose name
ends in ``ground_truth``) holding the label name of each skeleton frame,
logged at that frame's header stamp (``make-demo-bag`` writes log time =
stamp).  The label in force at time ``t`` is the last one logged at or
before ``t``; a window is scored against the label in force at its end
stamp.  top-1 is the fraction of windows whose label matches, mAcc the mean
over ground-truth classes of the per-class fraction.

The same truth, as segments (:func:`~skobj_ros.training.metrics.segments_from_timeline`),
scores the stream as action-segmentation work does: segmental F1@{10,25,50},
edit, delay to each new action, missed actions and switches per minute, for
the raw and the smoothed decisions (:func:`stream_scores`; the keys are those
of :func:`skobj_ros.training.metrics.stream_metrics`, merged into
``InferReport.metrics``), and what comes next: the next action a second or two
before each true action start and the error of ``next_in_s``, beside their
baselines (:func:`next_scores`: ``ANTICIPATION_KEYS`` of the same module).
Any other truth source plugs in as a list of ``(start_s, end_s, label)`` segments.
"""

from dataclasses import dataclass, field
import math
import time

import numpy as np
from skobj_ros.bags.bagio import CLOCK_LAG_SEC
# The -p / params-file readers are the table's (ROS-free, light); imported from here too.
from skobj_ros.core.params import parse_assignments, read_params_file  # noqa: F401

#: Stamps are compared with this tolerance (float seconds from sec + nanosec).
_EPS = 1e-6


@dataclass
class InferReport:
    """
    What one pass over a bag produced, for printing and tests.

    ``inputs`` is the :class:`~skobj_ros.core.inputs.InputMonitor` the
    messages went through, the node's own counters: ``rejected`` and
    ``skipped`` are its, ``messages`` adds the ground-truth messages.
    """

    results: list = field(default_factory=list)
    roles: object = None
    inputs: object = None
    ticks: int = 0
    seconds: float = 0.0
    ground_truth: list = field(default_factory=list)  # (log time s, label) in log order
    metrics: dict = None
    truth_source: str = None  # where the scored truth came from: the topic, or 'segments'
    truth_labels: list = field(default_factory=list)  # the truth's labels, sorted
    classes: tuple = ()  # the model's class names

    @property
    def unknown_labels(self):
        """Return the truth's labels that are not classes of the model (they score as wrong)."""
        known = set(self.classes)
        return [label for label in self.truth_labels if label not in known]

    @property
    def rejected(self):
        """Return (role, reason) -> messages dropped."""
        return self.inputs.rejected

    @property
    def skipped(self):
        """Return reason -> ticks without a window."""
        return self.inputs.skipped

    @property
    def messages(self):
        """Return role -> messages read (accepted or not; ground truth too)."""
        seen = self.inputs.messages()
        if self.ground_truth:
            seen['ground_truth'] = len(self.ground_truth)
        return seen


# -- parameters -----------------------------------------------------------------------------------
def resolve_params(overrides=None):
    """
    Return every recognizer parameter: the node's defaults updated by ``overrides``, checked.

    Unknown names and bad values raise ValueError with the node's wording
    (the one table: :func:`skobj_ros.core.params.resolve`).
    """
    from skobj_ros.core.params import resolve
    return resolve(overrides)


def build_recognizer(params):
    """Return the Recognizer the node would build from ``params`` (see resolve_params)."""
    from skobj_ros.core.recognizer import build_recognizer as build
    return build(params, no_model='no model: give --model M (or -p model_path:=M); this '
                                  'install has no bundled default model')


# -- inference ------------------------------------------------------------------------------------
def infer_bag(bag, recognizer, roles=None, lag=CLOCK_LAG_SEC, on_result=None, wrap=None,
              segments=None, batch=1):
    """
    Run ``recognizer`` over an open bag; return an InferReport (results in window order).

    ``segments`` is the truth as ``[(start_s, end_s, label)]`` in seconds from
    the bag's first accepted skeleton stamp (a segments CSV, as make-dataset
    reads it); it replaces a ground-truth topic, and time outside every
    segment is not scored.

    ``roles`` defaults to ``bag.pick_roles()``.  ``on_result(result)`` is
    called for each window as it is produced (to stream JSON lines out);
    ``wrap(messages, total)`` may wrap the message iterator (a progress bar).
    Each result's ``latency_ms`` is its compute time (encode + inference).

    ``batch`` > 1 classifies that many windows in one forward pass
    (:func:`~skobj_ros.core.cameras.run_batch`): the windows, their order and
    the smoothing are the same (a window's cut never depends on an earlier
    window's result), only faster on a long bag; ``latency_ms`` is then the
    window's encoding plus its share of the pass.
    """
    from skobj_ros.core.inputs import InputMonitor
    roles = roles or bag.pick_roles()
    inputs = InputMonitor({'': recognizer})
    report = InferReport(roles=roles, inputs=inputs,
                         classes=tuple(recognizer.meta.class_names))
    stride = recognizer.config.stride_sec
    topics = [t for t in (roles.skeletons, roles.objects, roles.ground_truth) if t]
    t_start = time.perf_counter()
    next_k = None
    newest, oldest = -math.inf, math.inf
    pending = []

    def flush():
        from skobj_ros.core.cameras import run_batch
        # a short last batch goes one window at a time: engines compiled for one shape
        # (OpenVINO) would otherwise compile once more for each new batch size
        groups = [pending[:]] if len(pending) == batch else [[snap] for snap in pending]
        pending.clear()
        for group in groups:
            t0 = time.perf_counter()
            results = run_batch([(recognizer, snap) for snap in group], recognizer.backend)
            share = (time.perf_counter() - t0) * 1e3 / len(group)
            for result in results:
                result['latency_ms'] = round(share, 3)
                inputs.count_windows()
                report.results.append(result)
                if on_result is not None:
                    on_result(result)

    def tick(k):
        now = k * stride
        report.ticks += 1
        snap, why = recognizer.snapshot(now)
        if snap is None:
            inputs.skip(why)
            return
        pending.append(snap)
        if len(pending) >= batch:
            flush()

    messages = bag.decoded(topics)
    if wrap is not None:
        messages = wrap(messages, sum(bag.topics[t].count for t in topics))
    for message, msg in messages:
        log_t = message.log_ns * 1e-9
        if next_k is None:
            next_k = math.floor((log_t - lag) / stride + _EPS)
        # Every grid point whose delivery horizon (g + lag) lies before this message ticks first.
        while next_k * stride + lag < log_t - 1e-9:
            tick(next_k)
            next_k += 1
        role = ('skeletons' if message.topic == roles.skeletons else
                'objects' if message.topic == roles.objects else 'ground_truth')
        if role == 'ground_truth':
            report.ground_truth.append((log_t, str(msg.data)))
            continue
        got = inputs.receive(role, msg, received=time.monotonic())
        if got.accepted and role == 'skeletons':
            newest = max(newest, got.frame.stamp)
            oldest = min(oldest, got.frame.stamp)
    if next_k is not None:
        # Flush: tick until the grid passes the newest frame (online, the clock stops earlier).
        while next_k * stride < max(newest, (bag.end_ns or 0) * 1e-9) + stride - 1e-9:
            tick(next_k)
            next_k += 1
    flush()
    report.seconds = time.perf_counter() - t_start
    from skobj_ros.training.metrics import segments_from_timeline, segments_timeline
    if segments is not None and math.isfinite(oldest):
        truth = [(oldest + a, oldest + b, label) for a, b, label in segments]
        timeline = segments_timeline(truth)
        report.truth_source = 'segments'
    elif report.ground_truth:
        truth, timeline = segments_from_timeline(report.ground_truth), report.ground_truth
        report.truth_source = roles.ground_truth
    else:
        return report
    report.truth_labels = sorted({label for _, _, label in truth})
    report.metrics = score_windows(report.results, timeline)
    report.metrics['smoothed'] = score_windows(report.results, timeline, key='smoothed_label')
    report.metrics.update(stream_scores(report.results, truth, stride))
    report.metrics.update(next_scores(report.results, truth, recognizer.smoother.task))
    return report


def stream_scores(results, segments, step=None):
    """
    Return the segment metrics of ``results`` (raw ``label``, ``smoothed_`` twins) vs ``segments``.

    ``segments``: truth ``[(start_s, end_s, label)]`` in the stamps' clock;
    ``step``: how long the last window's decision holds (the stride).
    """
    from skobj_ros.training.metrics import stream_metrics
    return stream_metrics(segments, [(r['stamp'], r['label']) for r in results],
                          [(r['stamp'], r['smoothed_label']) for r in results], step)


def next_decisions(results: list) -> list:
    """Return ``[(stamp, next action labels, next_in_s)]`` of ``action_result`` dicts."""
    return [(r['stamp'], [n['label'] for n in r.get('next_actions') or ()], r.get('next_in_s'))
            for r in results]


def next_scores(results: list, segments: list, task) -> dict:
    """
    Return the next-action scores of ``results`` vs ``segments`` (``ANTICIPATION_KEYS``).

    The baselines come from ``task``, the task model the recognizer used
    (:func:`skobj_ros.core.anticipation.baselines`).
    """
    from skobj_ros.core.anticipation import baselines
    from skobj_ros.training.metrics import anticipation_metrics
    return anticipation_metrics(segments, next_decisions(results), **baselines(task))


def label_at(timeline, stamps):
    """Return the ground-truth label in force at each stamp (None before the first one)."""
    if not timeline:
        return [None] * len(stamps)
    times = np.asarray([t for t, _ in timeline], dtype=np.float64)
    idx = np.searchsorted(times, np.asarray(stamps, dtype=np.float64) + _EPS, side='right') - 1
    return [timeline[i][1] if i >= 0 else None for i in idx.tolist()]


def score_windows(results, timeline, key='label'):
    """
    Return top-1, mAcc and per-class accuracy of windows against the ground-truth timeline.

    ``key`` picks the decision scored: ``label`` (each window's own) or
    ``smoothed_label`` (what ``action`` publishes; an unknown label counts as wrong).
    """
    from skobj_ros.training.metrics import summarize
    truth = label_at(timeline, [r['stamp'] for r in results])
    pairs = [(gt, r[key]) for gt, r in zip(truth, results) if gt is not None]
    names = sorted({gt for gt, _ in pairs} | {pred for _, pred in pairs})
    index = {name: i for i, name in enumerate(names)}
    summary = summarize([index[gt] for gt, _ in pairs], [index[pred] for _, pred in pairs],
                        names)
    nan = float('nan')
    return {
        'windows': summary['num_clips'],
        'top1': nan if summary['top1'] is None else summary['top1'],
        'mean_class_accuracy': nan if summary['mAcc'] is None else summary['mAcc'],
        'per_class': {c['name']: {'windows': c['clips'], 'accuracy': c['accuracy']}
                      for c in summary['per_class'] if c['clips']},
    }
