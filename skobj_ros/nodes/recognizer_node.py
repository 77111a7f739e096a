"""
The ``recognizer`` node: skeleton + object clouds in, action labels out.

It only wires topics, parameters and timers to :class:`skobj_ros.recognizer.Recognizer`.
Subscriptions and the stride timer run on the executor; the timer only copies
the window out and hands it to one inference thread, which encodes,
classifies and publishes. A slow window therefore never blocks the
subscriptions (torch releases the GIL while it computes), and no executor
thread pool is needed: rclpy's MultiThreadedExecutor busy-polls and, on a
2-core machine, starves torch's own threads (measured: 30 ms windows took
1-7 s under it).
"""

from collections import Counter
import json
import queue
import sys
import threading
import time

from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from skobj_ros.checkpoint import CheckpointError, load_checkpoint
from skobj_ros.clouds import CloudError, objects_from_cloud, skeletons_from_cloud
from skobj_ros.inference import make_backend, set_threads
from skobj_ros.nodes.params import check_value, descriptor, PARAMS
from skobj_ros.paths import default_model_path
from skobj_ros.recognizer import Recognizer, RecognizerConfig
from std_msgs.msg import String

#: Parameters that map one-to-one onto RecognizerConfig fields.
CORE_PARAMS = ('window_sec', 'stride_sec', 'min_frames', 'sync_slop', 'object_mode',
               'object_score_threshold', 'image_width', 'image_height', 'max_persons')

NO_MODEL_HELP = (
    'no model: model_path is empty and this install has no bundled default model. '
    'Train one with `python -m skobj_ros train ...`, or for a bring-up with random weights run '
    '`python -m skobj_ros make-checkpoint /tmp/random.safetensors` and pass '
    '`-p model_path:=/tmp/random.safetensors`.')


class StartupError(RuntimeError):
    """The node cannot start; the message is one line for the user."""


class InferenceWorker:
    """
    One thread that runs windows handed over by the timer, at most one queued.

    The timer asks :meth:`idle` before cutting a window, so a window is never
    cut only to be dropped; when inference is slower than the stride the
    ticks in between are counted as ``busy`` skips.
    """

    def __init__(self, run):
        self._run = run
        self._queue = queue.Queue(maxsize=1)
        self._idle = threading.Event()
        self._idle.set()
        self._thread = threading.Thread(target=self._loop, name='skobj_inference', daemon=True)
        self._thread.start()

    def idle(self):
        """Return whether nothing is running or queued."""
        return self._idle.is_set()

    def submit(self, snap):
        """Queue one snapshot for inference."""
        self._idle.clear()
        self._queue.put(snap)

    def _loop(self):
        while True:
            snap = self._queue.get()
            if snap is None:
                return
            try:
                self._run(snap)
            finally:
                self._idle.set()

    def stop(self, timeout=5.0):
        """Finish the window in progress, then end the thread."""
        self._queue.put(None)
        self._thread.join(timeout)


class RecognizerNode(Node):
    """Online action recognition for one camera: see README, "Topic contract"."""

    def __init__(self, **kwargs):
        super().__init__('recognizer', **kwargs)
        for param in PARAMS:
            self.declare_parameter(param.name, param.default, descriptor(param))
        p = {param.name: self.get_parameter(param.name).value for param in PARAMS}

        config = RecognizerConfig(**{k: p[k] for k in CORE_PARAMS})
        try:
            model_path = p['model_path'] or default_model_path()
            if not model_path:
                raise StartupError(NO_MODEL_HELP)
            config.validate()
            model, meta, checkpoint_id = load_checkpoint(str(model_path))
            set_threads(p['num_threads'])
            backend = make_backend(p['backend'], model)
        except (StartupError, CheckpointError, ValueError) as exc:
            self.destroy_node()
            raise StartupError(str(exc)) from None
        self.core = Recognizer(backend, meta, checkpoint_id, config)
        self.lock = threading.Lock()
        self.rejected = Counter()
        self.skipped = Counter()
        self.received = Counter()
        self.windows = 0
        self._objects_silent = False
        self._last_objects_received = None

        depth = p['qos_depth']
        reliability = (ReliabilityPolicy.BEST_EFFORT if p['qos'] == 'sensor_data'
                       else ReliabilityPolicy.RELIABLE)
        qos_in = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability)
        qos_out = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.sub_skeletons = self.create_subscription(
            PointCloud2, 'skeletons', self.on_skeletons, qos_in)
        self.sub_objects = self.create_subscription(
            PointCloud2, 'objects', self.on_objects, qos_in)
        self.pub_action = self.create_publisher(String, 'action', qos_out)
        self.pub_result = self.create_publisher(String, 'action_result', qos_out)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.after_set_parameters)

        if p['warmup']:
            t0 = time.perf_counter()
            self.core.warmup()
            self.get_logger().info(f'warm-up inference {1e3 * (time.perf_counter() - t0):.0f} ms')
        self.worker = InferenceWorker(self.run_window)
        self.timer = self.create_timer(config.stride_sec, self.on_timer)
        self.get_logger().info(
            f'model {checkpoint_id} ({meta.modality}, {len(meta.class_names)} classes, '
            f'clip {meta.clip_len}x{meta.heatmap_size[0]}x{meta.heatmap_size[1]}, '
            f'objects {self.core.object_mode}), backend {backend.name}, '
            f'window {config.window_sec} s every {config.stride_sec} s')

    # -- input callbacks -----------------------------------------------------------------------
    def on_skeletons(self, msg):
        """Parse and push one skeleton frame; bad messages are counted and dropped whole."""
        cfg = self.core.config
        try:
            frame = skeletons_from_cloud(msg, num_joints=len(self.core.meta.joint_names),
                                         image_size=(cfg.image_width, cfg.image_height),
                                         received=time.monotonic())
        except CloudError as exc:
            self._reject('skeletons', exc)
            return
        except Exception as exc:  # noqa: BLE001 - a callback must never raise
            self._reject('skeletons', exc, reason='internal')
            return
        self.received['skeletons'] += 1
        with self.lock:
            reset = self.core.add_skeletons(frame)
        if reset == 'backwards':
            self.get_logger().info('skeleton stamps went back by more than 1 s (bag loop or '
                                   'clock reset): window reset')
        elif reset:
            self.get_logger().debug(f'skeleton window reset ({reset})')

    def on_objects(self, msg):
        """Parse and buffer one object message; bad messages are counted and dropped whole."""
        cfg = self.core.config
        try:
            objects = objects_from_cloud(msg, num_classes=len(self.core.meta.object_classes),
                                         image_size=(cfg.image_width, cfg.image_height),
                                         received=time.monotonic())
        except CloudError as exc:
            self._reject('objects', exc)
            return
        except Exception as exc:  # noqa: BLE001 - a callback must never raise
            self._reject('objects', exc, reason='internal')
            return
        self.received['objects'] += 1
        with self.lock:
            reset = self.core.add_objects(objects)
            self._last_objects_received = objects.received
        if reset:
            self.get_logger().info('object stamps went back: object buffer reset')
        if self._objects_silent:
            self._objects_silent = False
            self.get_logger().info('object stream is back: object channels restored')

    def _reject(self, topic, exc, reason=None):
        reason = reason or getattr(exc, 'reason', 'invalid')
        self.rejected[(topic, reason)] += 1
        self.get_logger().warning(f'rejected {topic} message: {exc}',
                                  throttle_duration_sec=5.0)

    # -- inference -------------------------------------------------------------------------------
    def on_timer(self):
        """Cut the window if it is ready and the worker is free; never raises."""
        try:
            self._check_object_stream()
            if not self.worker.idle():
                self.skipped['busy'] += 1
                return
            # Under sim time the tick's clock value cuts the window (see Recognizer.snapshot).
            now = None
            if self.get_parameter('use_sim_time').value:
                now = self.get_clock().now().nanoseconds * 1e-9
            with self.lock:
                snap, why = self.core.snapshot(now)
            if snap is None:
                self.skipped[why] += 1
                return
            self.worker.submit(snap)
        except Exception as exc:  # noqa: BLE001 - keep recognizing after a bad window
            self.skipped['error'] += 1
            self.get_logger().error(f'window failed: {exc!r}', throttle_duration_sec=5.0)

    def run_window(self, snap):
        """Encode, classify and publish one window (inference thread); never raises."""
        try:
            result = self.core.run(snap)
            result['latency_ms'] = round(1e3 * (time.monotonic() - snap.newest_received), 3)
            self.pub_action.publish(String(data=result['label']))
            self.pub_result.publish(String(data=json.dumps(result)))
            self.windows += 1
        except Exception as exc:  # noqa: BLE001 - keep recognizing after a bad window
            self.skipped['error'] += 1
            self.get_logger().error(f'inference failed: {exc!r}', throttle_duration_sec=5.0)

    def destroy_node(self):
        """Stop the inference thread before the node's entities go away."""
        if hasattr(self, 'worker'):
            self.worker.stop()
        return super().destroy_node()

    def _check_object_stream(self):
        if self.core.meta.modality == 'skeleton':
            return
        last = self._last_objects_received
        timeout = self.get_parameter('object_timeout_sec').value
        silent = last is None or time.monotonic() - last > timeout
        if silent and not self._objects_silent and self.received['skeletons']:
            self._objects_silent = True
            self.get_logger().warning(
                f'object stream silent for more than {timeout} s: recognizing from skeletons '
                'only until objects come back')

    # -- parameters ------------------------------------------------------------------------------
    def on_set_parameters(self, params):
        """Validate runtime changes; a rejected change leaves the old value in force."""
        changes = {}
        for param in params:
            value = param.value
            reason = check_value(param.name, value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            if param.name in CORE_PARAMS:
                changes[param.name] = float(value) if param.type_ == Parameter.Type.DOUBLE \
                    else value
        if changes:
            fields = dict(vars(self.core.config))
            fields.update(changes)
            try:
                RecognizerConfig(**fields).validate()
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def after_set_parameters(self, params):
        """Apply accepted changes to the core (and the timer for a new stride)."""
        changes = {p.name: p.value for p in params if p.name in CORE_PARAMS}
        if not changes:
            return
        with self.lock:
            self.core.reconfigure(**changes)
        if 'stride_sec' in changes:
            self.timer.cancel()
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(changes['stride_sec'], self.on_timer)
        self.get_logger().info(f'parameters changed: {changes}')


def main(args=None):
    """Run the node until Ctrl-C / SIGTERM; exit 2 with one line if it cannot start."""
    rclpy.init(args=args)
    try:
        node = RecognizerNode()
    except StartupError as exc:
        print(f'recognizer: cannot start: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
