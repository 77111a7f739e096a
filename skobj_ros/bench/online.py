"""
Online benchmark: the real recognizer node fed at 30 Hz by a publisher process.

The node runs on a SingleThreadedExecutor (as ``main`` runs it), with its
own inference thread; the publisher is a child process
(:mod:`skobj_ros.tools.bench_publisher`) so the two never share a GIL. A client
node on the same executor collects ``action_result``. Dropped = sent minus
received by the node; rejected = the node's rejection counters. The
caller must have set the ROS environment (localhost only, a private
domain, a log dir) before calling :func:`run_online` or :func:`run_fresh`.

The node runs its default backend, ``auto``, which takes the checkpoint's
int8 model where its held-out agreement allows (>= 99 %): for the
paper-size network with random weights the bench makes that file first
with the ``quantize`` command's own function (:func:`prepare_int8`), on
synthetic windows, as a user makes it for their checkpoint.

The benchmark runs the node with :func:`run_fresh`, in a process of its
own, as ``ros2 run`` starts it: a main thread that has run torch ops has
its own OpenMP team, which makes the inference thread's team sleep
between ops (see ``InferenceWorker``) and would make the node look slower
than it is.
"""

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np


class _Collector:
    def __init__(self, node, topic='action_result'):
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.results = []
        self.arrivals = []
        self.lock = threading.Lock()
        self.sub = node.create_subscription(String, topic, self._on, qos)

    def _on(self, msg):
        with self.lock:
            self.results.append(json.loads(msg.data))
            self.arrivals.append(time.monotonic())


def _spin(executor, stop):
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.05)


def run_online(model_path, seconds=60.0, backend='auto', stride=0.2, rate=30.0, persons=2,
               per_class=10, num_threads=0, log=print, cameras=()):
    """
    Run the node for ``seconds`` of published stream; return the online figures.

    With ``cameras`` (namespaces) the publisher films the scene with each
    and the node runs with ``cameras``; the figures then come from
    :func:`_camera_figures`.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from skobj_ros.nodes.recognizer_node import RecognizerNode

    context = Context()
    rclpy.init(context=context)
    namespace = 'skobj_bench'
    params = {'model_path': str(model_path), 'backend': backend, 'stride_sec': float(stride),
              'num_threads': int(num_threads)}
    if cameras:
        params['cameras'] = list(cameras)
    try:
        t0 = time.perf_counter()
        node = RecognizerNode(context=context, namespace=namespace,
                              parameter_overrides=[Parameter(k, value=v)
                                                   for k, v in params.items()])
        startup = time.perf_counter() - t0
        client = rclpy.create_node('bench_client', namespace=namespace, context=context)
        collector = _Collector(client)
        per_camera = {cam: _Collector(client, f'{cam}/action_result') for cam in cameras}
        if cameras:
            collector = _Collector(client, 'action_result_fused')
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(client)
        stop = threading.Event()
        spinner = threading.Thread(target=_spin, args=(executor, stop), daemon=True)
        spinner.start()
        log(f'  node up in {startup:.2f} s (backend {node.core.backend.name}); publishing '
            f'{seconds:.0f} s at {rate:g} Hz ...')
        try:
            publisher = subprocess.run(
                [sys.executable, '-m', 'skobj_ros.tools.bench_publisher',
                 '--seconds', str(seconds), '--rate', str(rate), '--persons', str(persons),
                 '--per-class', str(per_class),
                 '--namespace', namespace, '--cameras', ','.join(cameras)],
                capture_output=True, text=True, timeout=seconds + 120)
            lines = publisher.stdout.strip().splitlines()
            sent = json.loads(lines[-1]) if lines else {'error': publisher.stderr[-500:]}
            time.sleep(2 * stride + 1.0)  # the windows cut from the last frames
        finally:
            stop.set()
            spinner.join(timeout=10)
            executor.shutdown(timeout_sec=2.0)
        inputs = node.inputs  # the node's one set of counters (core/inputs.InputMonitor)
        with node.lock:
            received = dict(inputs.received)
            rejected = sum(inputs.rejected.values())
            skipped = dict(inputs.skipped)
        backend_name = node.core.backend.name
        client.destroy_node()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    if 'error' in sent:
        raise RuntimeError(f'publisher failed: {sent["error"]}')
    if cameras:
        return _camera_figures(collector, per_camera, sent, received, rejected, skipped,
                               backend_name, stride)
    return _figures(collector, sent, received, rejected, skipped, startup, backend_name,
                    stride)


def _figures(collector, sent, received, rejected, skipped, startup, backend_name, stride):
    results, arrivals = collector.results, collector.arrivals
    latency = np.array([r['latency_ms'] for r in results], np.float64)
    compute = np.array([r['inference_ms'] + r['encode_ms'] for r in results], np.float64)
    span = arrivals[-1] - arrivals[0] if len(arrivals) > 1 else float('nan')
    dropped = (sent['skeletons'] - received.get('skeletons', 0)
               + sent['objects'] - received.get('objects', 0))
    pct = (lambda a, q: float(np.percentile(a, q)) if a.size else float('nan'))
    return {
        'online_backend': backend_name,
        'sent_skeletons': sent['skeletons'], 'sent_objects': sent['objects'],
        'received_skeletons': received.get('skeletons', 0),
        'received_objects': received.get('objects', 0),
        'dropped': int(dropped), 'rejected': int(rejected),
        'skipped': skipped, 'windows': len(results),
        'inference_hz': (len(results) - 1) / span if len(results) > 1 else 0.0,
        'busy_skips': int(skipped.get('busy', 0)),
        'target_hz': 1.0 / stride,
        'latency_p50_ms': pct(latency, 50), 'latency_p95_ms': pct(latency, 95),
        'latency_max_ms': pct(latency, 100),
        'online_window_ms': pct(compute, 50),
        'online_inference_ms': pct(np.array([r['inference_ms'] for r in results]), 50),
        'online_encode_ms': pct(np.array([r['encode_ms'] for r in results]), 50),
        'node_startup_s': startup, 'publisher_max_late_ms': sent.get('max_late_ms'),
        'node_max_rss_mb': _peak_rss_mb(),
    }


def _camera_figures(fused, per_camera, sent, received, rejected, skipped, backend_name, stride):
    """
    Return the several-camera figures (keys ``online_cameras_*``).

    A tick is served when every camera's window of it went out: ticks
    expected are the stream's seconds over the stride, ticks served the
    fused results whose window every camera took part in.
    """
    results = fused.results
    n = len(per_camera)
    compute = np.array([r['inference_ms'] + r['encode_ms']
                        for c in per_camera.values() for r in c.results if r.get('batch') == n])
    latency = np.array([r['latency_ms'] for r in results], np.float64)
    dropped = (sent['skeletons'] - received.get('skeletons', 0)
               + sent['objects'] - received.get('objects', 0))
    pct = (lambda a, q: float(np.percentile(a, q)) if a.size else None)
    return {
        'online_cameras_count': n, 'online_cameras_backend': backend_name,
        'online_cameras_stride_sec': stride,
        'online_cameras_sent': sent['skeletons'] + sent['objects'],
        'online_cameras_dropped': int(dropped), 'online_cameras_rejected': int(rejected),
        'online_cameras_skipped': skipped,
        'online_cameras_ticks_expected': int(sent['seconds'] // stride),
        'online_cameras_ticks_served': sum(len(r['cameras']) == n for r in results),
        'online_cameras_windows_per_camera': min(len(c.results) for c in per_camera.values()),
        'online_cameras_batch_ms_p50': pct(compute, 50),
        'online_cameras_latency_p50_ms': pct(latency, 50),
        'online_cameras_latency_p95_ms': pct(latency, 95),
        'online_cameras_node_max_rss_mb': _peak_rss_mb(),
    }


def _peak_rss_mb():
    """
    Return this process's peak resident memory (the node's, when run by run_fresh), MB.

    VmHWM belongs to the process's own address space; getrusage's maxrss
    would also count the parent's size at the fork before the exec.
    """
    try:
        for line in open('/proc/self/status'):
            if line.startswith('VmHWM:'):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def prepare_int8(model_path, tmp, log=print, calibration=64, held_out=100):
    """
    Make ``<model>.int8.onnx`` beside a checkpoint that has no usable one; return its figures.

    Calibrated on synthetic windows and scored on held-out ones, as
    ``python -m skobj_ros quantize --model MODEL --data SYNTH.pkl`` does; the node
    then uses it under ``auto`` only if its top-1 agreement is >= 99 %.
    """
    from skobj_ros.backends.quantize import find_int8
    from skobj_ros.datasets import synth
    from skobj_ros.networks.checkpoint import read_checkpoint_meta
    from skobj_ros.training.quantize import quantize_checkpoint
    _, checkpoint_id = read_checkpoint_meta(str(model_path))
    found, why = find_int8(str(model_path), checkpoint_id)
    if found is not None:
        return {'online_int8': f'found {found.name}'}
    data = os.path.join(tmp, 'online_int8_windows.pkl')
    synth.save_annotations(data, synth.generate_dataset(calibration, held_out, seed=11))
    log(f'  quantizing {os.path.basename(model_path)} for the node ({why}) ...')
    figures = quantize_checkpoint(str(model_path), data, count=calibration,
                                  log=lambda text: log('  ' + text))
    log(f'  int8: top-1 agreement with fp32 {100 * figures["top1_agreement"]:.1f} % on '
        f'{figures["windows"]} held-out windows')
    return {'online_int8': f'made here: {figures["windows"]} held-out windows, agreement '
                           f'{100 * figures["top1_agreement"]:.1f} %',
            'online_int8_agreement': figures['top1_agreement']}


def run_fresh(model_path, seconds=60.0, num_threads=0, cameras=(), stride=None):
    """Run :func:`run_online` in a fresh Python process (its log goes to our stderr)."""
    extra = ['--cameras', ','.join(cameras)] if cameras else []
    extra += ['--stride', str(stride)] if stride else []
    proc = subprocess.run(
        [sys.executable, '-m', 'skobj_ros.tools.bench_online', str(model_path), '--seconds',
         str(seconds), '--threads', str(num_threads), *extra],
        stdout=subprocess.PIPE, stderr=None, text=True, timeout=seconds + 300,
        env=dict(os.environ))
    lines = [line for line in proc.stdout.splitlines() if line.startswith('{')]
    if proc.returncode or not lines:
        raise RuntimeError(f'online run failed (exit {proc.returncode})')
    return json.loads(lines[-1])
