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
"""

import argparse
from collections import Counter
from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import sys
import time

import numpy as np

from skobj_ros.bags.bagio import BagError, open_bag

#: Bag seconds by which ``replay --clock`` publishes messages ahead of its clock.
CLOCK_LAG_SEC = 0.02

#: Stamps are compared with this tolerance (float seconds from sec + nanosec).
_EPS = 1e-6


@dataclass
class InferReport:
    """What one pass over a bag produced, for printing and tests."""

    results: list = field(default_factory=list)
    roles: object = None
    messages: Counter = field(default_factory=Counter)
    rejected: Counter = field(default_factory=Counter)
    skipped: Counter = field(default_factory=Counter)
    ticks: int = 0
    seconds: float = 0.0
    ground_truth: list = field(default_factory=list)  # (log time s, label) in log order
    metrics: dict = None


# -- parameters -----------------------------------------------------------------------------------
def parse_assignments(pairs):
    """Return ``{name: value}`` from ``name:=value`` strings, values read as YAML scalars."""
    import yaml
    out = {}
    for pair in pairs or ():
        name, sep, text = pair.partition(':=')
        if not sep or not name:
            raise ValueError(f'-p {pair!r}: expected NAME:=VALUE')
        out[name.strip()] = yaml.safe_load(text) if text.strip() else ''
    return out


def read_params_file(path):
    """
    Return the recognizer parameters of a ROS 2 params file (``/**`` or ``recognizer`` entries).

    The node-specific entry wins over ``/**``, as in ROS.
    """
    import yaml
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f'params file {path}: {exc}') from None
    out = {}
    for key in ('/**', 'recognizer', '/recognizer'):
        entry = data.get(key) if isinstance(data, dict) else None
        if isinstance(entry, dict):
            out.update(entry.get('ros__parameters') or {})
    return out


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
def infer_bag(bag, recognizer, roles=None, lag=CLOCK_LAG_SEC, on_result=None):
    """
    Run ``recognizer`` over an open bag; return an InferReport (results in window order).

    ``roles`` defaults to ``bag.pick_roles()``.  ``on_result(result)`` is
    called for each window as it is produced (to stream JSON lines out).
    Each result's ``latency_ms`` is its compute time (encode + inference).
    """
    from skobj_ros.clouds import CloudError, objects_from_cloud, skeletons_from_cloud
    roles = roles or bag.pick_roles()
    report = InferReport(roles=roles)
    cfg = recognizer.config
    stride = cfg.stride_sec
    num_joints = len(recognizer.meta.joint_names)
    num_classes = len(recognizer.meta.object_classes)
    topics = [t for t in (roles.skeletons, roles.objects, roles.ground_truth) if t]
    t_start = time.perf_counter()
    next_k = None
    newest = -math.inf

    def tick(k):
        now = k * stride
        report.ticks += 1
        snap, why = recognizer.snapshot(now)
        if snap is None:
            report.skipped[why] += 1
            return
        t0 = time.perf_counter()
        result = recognizer.run(snap)
        result['latency_ms'] = round((time.perf_counter() - t0) * 1e3, 3)
        report.results.append(result)
        if on_result is not None:
            on_result(result)

    for message, msg in bag.decoded(topics):
        log_t = message.log_ns * 1e-9
        if next_k is None:
            next_k = math.floor((log_t - lag) / stride + _EPS)
        # Every grid point whose delivery horizon (g + lag) lies before this message ticks first.
        while next_k * stride + lag < log_t - 1e-9:
            tick(next_k)
            next_k += 1
        role = ('skeletons' if message.topic == roles.skeletons else
                'objects' if message.topic == roles.objects else 'ground_truth')
        report.messages[role] += 1
        if role == 'ground_truth':
            report.ground_truth.append((log_t, str(msg.data)))
            continue
        try:
            if role == 'skeletons':
                frame = skeletons_from_cloud(msg, num_joints=num_joints,
                                             image_size=(cfg.image_width, cfg.image_height),
                                             received=time.monotonic())
                newest = max(newest, frame.stamp)
                recognizer.add_skeletons(frame)
            else:
                recognizer.add_objects(objects_from_cloud(
                    msg, num_classes=num_classes, image_size=(cfg.image_width, cfg.image_height),
                    received=time.monotonic()))
        except CloudError as exc:
            report.rejected[(role, exc.reason)] += 1
    if next_k is not None:
        # Flush: tick until the grid passes the newest frame (online, the clock stops earlier).
        while next_k * stride < max(newest, (bag.end_ns or 0) * 1e-9) + stride - 1e-9:
            tick(next_k)
            next_k += 1
    report.seconds = time.perf_counter() - t_start
    if report.ground_truth:
        report.metrics = score_windows(report.results, report.ground_truth)
    return report


def label_at(timeline, stamps):
    """Return the ground-truth label in force at each stamp (None before the first one)."""
    if not timeline:
        return [None] * len(stamps)
    times = np.asarray([t for t, _ in timeline], dtype=np.float64)
    idx = np.searchsorted(times, np.asarray(stamps, dtype=np.float64) + _EPS, side='right') - 1
    return [timeline[i][1] if i >= 0 else None for i in idx.tolist()]


def score_windows(results, timeline):
    """Return top-1, mAcc and per-class accuracy of windows against the ground-truth timeline."""
    truth = label_at(timeline, [r['stamp'] for r in results])
    pairs = [(gt, r['label']) for gt, r in zip(truth, results) if gt is not None]
    per_class = {}
    for gt in sorted({gt for gt, _ in pairs}):
        hits = [pred == gt for g, pred in pairs if g == gt]
        per_class[gt] = {'windows': len(hits), 'accuracy': float(np.mean(hits))}
    return {
        'windows': len(pairs),
        'top1': float(np.mean([gt == pred for gt, pred in pairs])) if pairs else float('nan'),
        'mean_class_accuracy': (float(np.mean([c['accuracy'] for c in per_class.values()]))
                                if per_class else float('nan')),
        'per_class': per_class,
    }


# -- command line ---------------------------------------------------------------------------------
def build_parser():
    """Return the argparse parser of ``python -m skobj_ros infer-bag``."""
    parser = argparse.ArgumentParser(
        prog='python -m skobj_ros infer-bag',
        description='Run the recognizer core over a recorded bag without DDS, as fast as the '
                    'CPU allows; one action_result JSON line per window. With a ground-truth '
                    'topic, print top-1 and mAcc.')
    parser.add_argument('bag', help='rosbag2 folder, or an .mcap / .db3 file')
    parser.add_argument('--model', help='checkpoint (.safetensors); default: the bundled model')
    parser.add_argument('--out', help='JSON-lines output file (default: standard output)')
    parser.add_argument('--backend', help='inference backend (as the node parameter)')
    parser.add_argument('--skeletons', help='skeleton topic (default: the one ending in '
                                            '"skeletons")')
    parser.add_argument('--objects', help='object topic (default: the one ending in "objects")')
    parser.add_argument('--ground-truth', help='std_msgs/String label topic (default: the one '
                                               'ending in "ground_truth")')
    parser.add_argument('--params-file', help='ROS 2 params file (as the node takes)')
    parser.add_argument('-p', dest='params', action='append', default=[], metavar='NAME:=VALUE',
                        help='recognizer parameter (repeatable), e.g. -p stride_sec:=0.25')
    parser.add_argument('--lag', type=float, default=CLOCK_LAG_SEC,
                        help='delivery lead of replay --clock, bag seconds (match the replay)')
    return parser


def main(argv=None):
    """Run ``python -m skobj_ros infer-bag``; exit 2 with one line on a bad bag or setting."""
    args = build_parser().parse_args(argv)
    from skobj_ros.backends import retain_freed_memory
    retain_freed_memory()  # the command owns its process (see the function)
    try:
        overrides = read_params_file(args.params_file) if args.params_file else {}
        overrides.update(parse_assignments(args.params))
        if args.model:
            overrides['model_path'] = args.model
        if args.backend:
            overrides['backend'] = args.backend
        params = resolve_params(overrides)
        with open_bag(args.bag) as bag:
            roles = bag.pick_roles(args.skeletons, args.objects, args.ground_truth)
            from skobj_ros.networks.checkpoint import CheckpointError
            try:
                recognizer = build_recognizer(params)
            except CheckpointError as exc:
                raise ValueError(str(exc)) from None
            out = open(args.out, 'w') if args.out else sys.stdout
            try:
                report = infer_bag(bag, recognizer, roles, lag=args.lag,
                                   on_result=lambda r: out.write(json.dumps(r) + '\n'))
            finally:
                if args.out:
                    out.close()
    except (BagError, ValueError) as exc:
        print(f'infer-bag: {exc}', file=sys.stderr)
        return 2
    summary = sys.stdout if args.out else sys.stderr
    print(format_summary(report), file=summary)
    return 0


def format_summary(report):
    """Return the human-readable lines printed after a run."""
    n = len(report.results)
    rate = n / report.seconds if report.seconds > 0 else float('inf')
    lines = [f'{n} windows from {report.messages["skeletons"]} skeleton and '
             f'{report.messages["objects"]} object messages in {report.seconds:.2f} s '
             f'({rate:.1f} windows/s); skeletons {report.roles.skeletons}, objects '
             f'{report.roles.objects or "none"}']
    if report.rejected:
        lines.append('rejected messages: ' + ', '.join(
            f'{role}/{reason} {count}'
            for (role, reason), count in sorted(report.rejected.items())))
    m = report.metrics
    if m is not None:
        lines.append(f'ground truth {report.roles.ground_truth}: top-1 {100 * m["top1"]:.1f} %, '
                     f'mAcc {100 * m["mean_class_accuracy"]:.1f} % over {len(m["per_class"])} '
                     f'classes ({m["windows"]} windows)')
        known = {r['label'] for r in report.results} | set(
            report.results[0]['scores'] if report.results else ())
        unknown = sorted(set(m['per_class']) - known)
        if unknown:
            lines.append(f'note: {len(unknown)} ground-truth labels are not classes of this '
                         f'model (e.g. {unknown[0]!r})')
    return '\n'.join(lines)


# -- demo bag -------------------------------------------------------------------------------------
#: Header stamp of the demo bag's first frame (fixed, so the same seed gives the same bag).
DEMO_START_NS = 1_700_000_000 * 1_000_000_000
DEMO_TOPICS = ('/skeletons', '/objects', '/ground_truth')


def make_demo_bag(out, seconds=60.0, seed=0):
    """
    Write the demo bag from the synthetic stream; return ``(frames, labels used)``.

    One skeleton cloud, one object cloud (empty when nothing is detected: a
    detector publishes every frame) and one ground-truth label per frame, all
    stamped and logged at the frame's time, so replay and infer-bag line
    up.  MCAP with zstd chunks; 60 s is about 1 MB.
    """
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from skobj_ros.bags.bagio import BagWriter, POINTCLOUD2, STRING
    from skobj_ros.clouds import objects_to_cloud, skeletons_to_cloud
    from skobj_ros.datasets.synth import generate_stream
    from std_msgs.msg import String
    if not 0 < seconds <= 3600:
        raise ValueError(f'seconds must be in (0, 3600], got {seconds}')
    segments = max(2, int(seconds / 2) + 2)
    while True:
        stream = generate_stream(n_segments=segments, seed=seed)
        fps = float(stream['fps'])
        n = int(round(seconds * fps))
        if stream['keypoint'].shape[1] >= n:
            break
        segments *= 2
    names = stream['classes']
    kp, ks = stream['keypoint'][:, :n], stream['keypoint_score'][:, :n]
    present = ks.max(axis=2) > 0  # [M, T]: a person is in a frame if any joint is seen
    with BagWriter(out, storage='mcap', compress=True) as writer:
        for topic, typename in zip(DEMO_TOPICS, (POINTCLOUD2, POINTCLOUD2, STRING)):
            writer.add_topic(topic, typename)
        for i in range(n):
            ns = DEMO_START_NS + int(round(i * 1e9 / fps))
            stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            who = np.flatnonzero(present[:, i])
            writer.write('/skeletons', ns, serialize_message(skeletons_to_cloud(
                kp[who, i], ks[who, i], stamp, persons=who)))
            seen = stream['object_score'][i] > 0
            writer.write('/objects', ns, serialize_message(objects_to_cloud(
                stream['object_xy'][i][seen], stream['object_score'][i][seen],
                stream['object_class'][i][seen], stamp)))
            writer.write('/ground_truth', ns, serialize_message(
                String(data=names[int(stream['label'][i])])))
    used = sorted({names[int(x)] for x in stream['label'][:n]})
    return n, used


def demo_main(argv=None):
    """Run ``python -m skobj_ros make-demo-bag OUT.mcap``."""
    parser = argparse.ArgumentParser(
        prog='python -m skobj_ros make-demo-bag',
        description='Write a demo bag (MCAP) of the synthetic assembly stream: skeletons, '
                    'objects and a ground_truth label topic.')
    parser.add_argument('out', help='output: a file ending in .mcap, or a new folder')
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    try:
        frames, used = make_demo_bag(args.out, seconds=args.seconds, seed=args.seed)
    except (BagError, ValueError) as exc:
        print(f'make-demo-bag: {exc}', file=sys.stderr)
        return 2
    size = sum(p.stat().st_size for p in Path(args.out).rglob('*')) if Path(args.out).is_dir() \
        else Path(args.out).stat().st_size
    print(f'wrote {args.out}: {frames} frames, {len(used)} labels, {size / 1e6:.2f} MB')
    return 0
