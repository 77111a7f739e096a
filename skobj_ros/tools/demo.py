"""
The live demo: a synthetic assembly cell and the recognizer, over real DDS.

``python -m skobj_ros demo`` starts two processes — the recognizer with
the bundled model and ``demo-source``, which plays a scripted sequence of
actions from the synthetic generator in real time — then listens to both
and prints each recognized action beside the ground truth, ending with an
accuracy line. It works without a terminal (CI, ``</dev/null``), ends
everything on Ctrl-C, and exits non-zero if the recognizer fails.

Ground truth travels on ``ground_truth`` (``std_msgs/String``, the label
name), one message right after each skeleton frame, as in the demo bag; the
label is in force from the message's time (its arrival time here, less
:data:`TRUTH_ARRIVAL_SEC`; its log time in a bag), which on one machine is
the frame's stamp to a few milliseconds. Windows are scored as on every
stream (:mod:`skobj_ros.training.metrics`, as ``stream-report`` and
``infer-bag`` score them): against the label in force at the window's end,
the action a cobot must know about now, plus segmental F1, delay to each new
action and missed actions of the published (smoothed) label.

``demo --num-cameras N`` (1-3) films the same scene (one 3D body, one set of
parts) through the generator's top, front and side cameras: the source
publishes ``<view>/skeletons`` and ``<view>/objects`` per camera, the
recognizer runs with ``cameras:=[...]``, and the demo prints the fused
result per tick and, at the end, each view's accuracy beside the fused one.
``--offline`` runs the same stream through the same core
(:class:`skobj_ros.core.cameras.CameraSet`) without ROS, one tick every
stride on the stream's clock, so every tick is served whatever the CPU:
the reproducible single-view vs fused comparison.
"""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time

from skobj_ros.tools.demo_source import CAMERA_VIEWS, OBJECT_SOURCES


#: A frame's ground-truth message arrives at most this long after the frame's stamp (under
#: half a frame at 15 fps, so it is never taken for the previous frame's).
TRUTH_ARRIVAL_SEC = 0.03


def _ensure_local_dds():
    """Keep DDS on this machine, in a private domain, with logs in a temp dir."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(5 + os.getpid() % 90))
    os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='skobj_ros_demo_log_'))


def label_at_end(truth, results, key='label'):
    """Return ``(truth at each result's end stamp or None, its decision under key)`` pairs."""
    from skobj_ros.bags.infer import label_at
    gts = label_at(truth, [r['stamp'] for r in results])
    return [(gt, r.get(key, r['label'])) for gt, r in zip(gts, results)]


def next_text(result: dict) -> str:
    """
    Return ``next: <label> in <s> s`` for an ``action_result`` (the first of ``next_actions``).

    What comes after the published action: where that is not the window's own
    label (the line's), it is named, ``(after <published>)``. Empty for a
    result without the keys (a fused one); ``next: (no task model)`` when the
    recognizer has no script to tell it (``next_source`` none).
    """
    if 'next_source' not in result:
        return ''
    upcoming = result.get('next_actions') or ()
    if not upcoming or result.get('next_in_s') is None:
        return 'next: (no task model)'
    text = f'next: {upcoming[0]["label"]} in {result["next_in_s"]:.1f} s'
    published = result.get('smoothed_label', result['label'])
    return text if published == result['label'] else f'{text} (after {published})'


def right_at_end(truth, results):
    """Return ``(windows naming the action at their end, windows with a truth)``."""
    pairs = [(gt, lab) for gt, lab in label_at_end(truth, results) if gt is not None]
    return sum(gt == lab for gt, lab in pairs), len(pairs)


def stream_summary(truth, results, stride):
    """Return the demo's closing lines: window top-1 and the published label's stream scores."""
    from skobj_ros.training.metrics import segments_from_timeline, stream_metrics
    m = stream_metrics(segments_from_timeline(truth),
                       [(r['stamp'], r['label']) for r in results],
                       [(r['stamp'], r.get('smoothed_label', r['label'])) for r in results],
                       stride)

    def pct(key):
        return 'n/a' if m[key] is None else f'{100.0 * m[key]:.1f}%'

    def num(key, fmt):
        return 'n/a' if m[key] is None else fmt.format(m[key])
    return [f'accuracy {pct("window_top1")} over {m["scored_windows"]} windows (the action '
            f'in force at the end of each; smoothed, as published on action: '
            f'{pct("smoothed_window_top1")})',
            f'on the stream (published label): F1@25 {num("smoothed_f1_25", "{:.2f}")}, '
            f'delay to a new action {num("smoothed_delay_median_s", "{:.2f}")} s median, '
            f'{num("smoothed_delay_p90_s", "{:.2f}")} s p90, missed '
            f'{m["smoothed_missed_segments"]} of {m["smoothed_segments"]} actions, '
            f'{num("smoothed_switches_per_min", "{:.1f}")} switches/min (truth '
            f'{num("smoothed_truth_switches_per_min", "{:.1f}")})']


# -- offline: the same stream and core, without ROS -------------------------------------------
def offline_accuracy(model='', views=CAMERA_VIEWS, seconds=60.0, seed=7, stride=0.5,
                     window=2.0, segments=24, log=print):
    """
    Return {view: (correct, windows)} plus 'fused', for the stream filmed by ``views``.

    A window is correct when it names the action in force at its end.

    Messages go through the topic contract (``clouds``) into one
    :class:`~skobj_ros.core.cameras.CameraSet`; each stride tick on the
    stream's clock cuts every camera's window (frames up to the tick, as
    under sim time) and classifies them in one batch.
    """
    from skobj_ros.bags.infer import resolve_params
    from skobj_ros.core.cameras import CameraSet
    from skobj_ros.core.recognizer import build_recognizer
    from skobj_ros.datasets.synth import generate_stream
    from skobj_ros.messages.clouds import (objects_from_cloud, objects_to_cloud,
                                           skeletons_from_cloud, skeletons_to_cloud)
    stream = generate_stream(n_segments=segments, seed=seed, views=tuple(views))
    params = resolve_params({'model_path': model, 'stride_sec': stride, 'window_sec': window,
                             'cameras': list(views)})
    cams = CameraSet(build_recognizer(params), views)
    meta = cams.first.meta
    fps = float(stream['fps'])
    n = min(len(stream['stamp']), int(seconds * fps))
    truth = [(i / fps, stream['classes'][int(stream['label'][i])]) for i in range(n)]
    got = {name: [] for name in (*views, 'fused')}
    tick = stride
    for i in range(n):
        stamp = i / fps
        for view in views:
            v = stream['views'][view]
            valid = v['object_score'][i] > 0
            core = cams.cores[view]
            core.add_skeletons(skeletons_from_cloud(
                skeletons_to_cloud(v['keypoint'][:, i], v['keypoint_score'][:, i], stamp),
                num_joints=len(meta.joint_names)))
            core.add_objects(objects_from_cloud(
                objects_to_cloud(v['object_xy'][i][valid], v['object_score'][i][valid],
                                 v['object_class'][i][valid], stamp),
                num_classes=len(meta.object_classes)))
        if stamp + 1.0 / fps <= tick:  # the tick's last frame is not in yet
            continue
        ready, _ = cams.snapshots(now=tick)
        tick += stride
        if not ready:
            continue
        out, fused, _ = cams.run(ready)
        for name, result in out + [('fused', fused)]:
            got[name].append(result)
    score = {}
    for name, results in got.items():
        score[name] = right_at_end(truth, results)
        log(f'accuracy {name}{"" if name == "fused" else " camera alone"} '
            f'{100.0 * score[name][0] / max(score[name][1], 1):.1f}% over {score[name][1]} '
            'windows (offline)')
    return score


# -- the orchestrator ---------------------------------------------------------------------------
def _start(args, stderr=None):
    return subprocess.Popen([sys.executable, '-m', 'skobj_ros', *args], env=dict(os.environ),
                            stdin=subprocess.DEVNULL, start_new_session=True, stderr=stderr)


def _stop(proc, timeout=5.0):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def main(argv=None):
    """Run ``python -m skobj_ros demo``; return 0 on success, non-zero if the recognizer failed."""
    from skobj_ros.cli import command_parser, renamed
    from skobj_ros.core.params import default
    parser = command_parser(
        'demo',
        description='Live demo: the recognizer against a synthetic assembly cell over DDS.')
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--seed', type=int, default=7)
    parser.add_argument('--model', default='', help='checkpoint (default: the bundled model)')
    parser.add_argument('--stride', type=float, default=default('stride_sec'),
                        help='stride_sec of the recognizer')
    parser.add_argument('--window', type=float, default=default('window_sec'),
                        help='window_sec of the recognizer')
    parser.add_argument('--object-source', dest='objects', choices=OBJECT_SOURCES,
                        default='centers',
                        help='centers: the cell publishes object centers; masks: it publishes '
                             'segmentation masks and mask_centers turns them into centers')
    parser.add_argument('-p', dest='params', action='append', default=[],
                        metavar='NAME:=VALUE',
                        help='extra recognizer parameter, e.g. -p smoothing_windows:=1')
    parser.add_argument('--num-cameras', dest='cameras', type=int, default=0,
                        help='film the cell with 1-3 cameras (top, front, side) and fuse them; '
                             '0 = one camera on the plain topics')
    parser.add_argument('--offline', action='store_true',
                        help='with --num-cameras: the same stream through the same core without '
                             'ROS, every tick served (single-view vs fused accuracy)')
    renamed(parser, '--objects', '--object-source', 'objects', choices=OBJECT_SOURCES)
    renamed(parser, '--cameras', '--num-cameras', 'cameras', type=int)
    args = parser.parse_args(argv)
    if not 0 <= args.cameras <= len(CAMERA_VIEWS):
        parser.error(f'--num-cameras {args.cameras}: must be 0-{len(CAMERA_VIEWS)}')
    if args.cameras and args.objects != 'centers':
        parser.error('--num-cameras runs with object centers (--object-source centers)')
    views = CAMERA_VIEWS[:args.cameras]
    if args.offline:
        if not views:
            parser.error('--offline needs --num-cameras 1-3')
        offline_accuracy(args.model, views, args.seconds, args.seed, args.stride, args.window,
                         log=lambda text: print(text, flush=True))
        return 0
    _ensure_local_dds()

    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    ns = '/skobj_demo'
    rec_log = tempfile.TemporaryFile(mode='w+')
    model = ['-p', f'model_path:={args.model}'] if args.model else []
    if views:
        model += ['-p', 'cameras:=[' + ','.join(f"'{v}'" for v in views) + ']']
    rec = _start(['recognizer', '--ros-args', '-r', f'__ns:={ns}', *model,
                  '-p', f'stride_sec:={args.stride}', '-p', f'window_sec:={args.window}',
                  *[a for p in args.params for a in ('-p', p)]],
                 stderr=rec_log)
    src = centers = None
    if args.objects == 'masks':
        # The maps are MASK_SCALE of the camera image: centers go out in camera pixels.
        centers = _start(['mask_centers', '--ros-args', '-r', f'__ns:={ns}',
                          '-p', 'output_width:=1920', '-p', 'output_height:=1080'])
    rclpy.init()
    node = rclpy.create_node('demo_monitor', namespace=ns)
    reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE)
    truth, results = [], []
    node.create_subscription(String, 'ground_truth',
                             lambda m: truth.append((time.time() - TRUTH_ARRIVAL_SEC, m.data)),
                             reliable)
    shown_topic = 'action_result_fused' if views else 'action_result'
    node.create_subscription(String, shown_topic,
                             lambda m: results.append(json.loads(m.data)), reliable)
    per_view = {view: [] for view in views}
    for view in views:
        node.create_subscription(String, f'{view}/action_result',
                                 lambda m, v=view: per_view[v].append(json.loads(m.data)),
                                 reliable)
    shown = 0
    code = 0
    print(f'skobj_ros demo: starting the recognizer and a {args.seconds:.0f} s synthetic cell '
          f'(objects from {args.objects}) ...', flush=True)
    try:
        deadline = time.monotonic() + 120
        while node.count_publishers(f'{ns}/{shown_topic}') == 0:
            rclpy.spin_once(node, timeout_sec=0.1)
            if rec.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError('the recognizer did not start')
        if centers is not None:
            while node.count_publishers(f'{ns}/objects') == 0:
                rclpy.spin_once(node, timeout_sec=0.1)
                if centers.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError('mask_centers did not start')
        src = _start(['demo-source', '--seconds', str(args.seconds), '--seed', str(args.seed),
                      '--object-source', args.objects, '--num-cameras', str(len(views)),
                      '--ros-args', '-r', f'__ns:={ns}'])
        t_start = None
        print(f'{"time":>6}  {"recognized":<36} {"score":>5}   {"ground truth":<36}', flush=True)
        while True:
            rclpy.spin_once(node, timeout_sec=0.1)
            while shown < len(results):
                r = results[shown]
                shown += 1
                t_start = t_start or r['window_start']
                gt = label_at_end(truth, [r])[0][0]
                ok = gt == r['label']
                took = f'  [{"+".join(r["cameras"])}]' if views else ''
                print(f'{r["stamp"] - t_start:6.1f}  {r["label"]:<36} {r["score"]:5.2f}   '
                      f'{gt or "?":<36} {"ok" if ok else "--"}{took}  {next_text(r)}'.rstrip(),
                      flush=True)
            if rec.poll() is not None:
                raise RuntimeError(f'the recognizer exited with code {rec.returncode}')
            if src.poll() is not None:
                end = time.monotonic() + 2 * args.stride + 1.0  # drain the last windows
                while time.monotonic() < end:
                    rclpy.spin_once(node, timeout_sec=0.05)
                if shown == len(results):
                    break
    except KeyboardInterrupt:
        print('\ninterrupted', flush=True)
        code = 130
    except RuntimeError as exc:
        print(f'demo: {exc}', file=sys.stderr, flush=True)
        code = 1
    finally:
        for proc in (src, centers, rec):
            if proc is not None:
                _stop(proc)
        rec_log.seek(0)
        err = rec_log.read()
        node.destroy_node()
        rclpy.try_shutdown()
    if code == 1 and err:
        print(err.strip().splitlines()[-1], file=sys.stderr)
    for view in views:
        got = per_view[view]
        right, total = right_at_end(truth, got)
        if total:
            print(f'accuracy {view} camera alone {100.0 * right / total:.1f}% over {total} '
                  'windows', flush=True)
    if shown:
        if not views:
            with_objects = sum(1 for r in results[:shown] if r.get('object_frames'))
            print(f'objects in {with_objects} of {shown} windows ({args.objects})', flush=True)
        lines = stream_summary(truth, results[:shown], args.stride)
        print(('fused ' if views else '') + '\n'.join(lines), flush=True)
    elif code == 0:
        print('demo: the recognizer published no result', file=sys.stderr)
        code = 1
    if code == 0 and rec.returncode not in (0, None, -signal.SIGINT):
        code = 1
    return code
