"""
The ``recognizer`` node: skeleton + object clouds in, action labels out.

It only wires topics, parameters and timers to :class:`skobj_ros.core.recognizer.Recognizer`.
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
import math
import queue
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from skobj_ros.backends.onednn import retain_freed_memory
from skobj_ros.clouds import CloudError, objects_from_cloud, skeletons_from_cloud
from skobj_ros.core.diagnostics import Diagnostics, NodeState
from skobj_ros.core.recognizer import build_recognizer, RecognizerConfig
from skobj_ros.nodes.params import check_value, declared_default, descriptor, PARAMS, read_value
from std_msgs.msg import String

#: Parameters that map one-to-one onto RecognizerConfig fields.
CORE_PARAMS = ('window_sec', 'stride_sec', 'min_frames', 'sync_slop', 'object_mode',
               'object_score_threshold', 'image_width', 'image_height', 'max_persons')

NO_MODEL_HELP = (
    'no model: model_path is empty and this install has no bundled default model. '
    'Train one with `python -m skobj_ros train ...`, or for a bring-up with random weights run '
    '`python -m skobj_ros make-checkpoint /tmp/random.safetensors` and pass '
    '`-p model_path:=/tmp/random.safetensors`.')


#: Checkpoint fields checked at start against the parameters that set them.
EXPECT_PARAMS = {'class_names': 'expected_classes', 'object_classes': 'expected_object_classes'}

#: Seconds the inference thread may take to finish its window at shutdown (SIGINT/SIGTERM must
#: end the process within 2 s; a window is well under a second on the default model).
STOP_TIMEOUT_SEC = 1.0


#: [bags] Timer callbacks per stride under sim time (each grid point is still cut once).
SIM_SUBTICKS = 10


class StartupError(RuntimeError):
    """The node cannot start; the message is one line for the user."""


class _Call:
    """A function for the inference thread to run, and what came of it."""

    def __init__(self, fn):
        self.fn = fn
        self.done = threading.Event()
        self.value = self.error = None

    def __call__(self):
        try:
            self.value = self.fn()
        except BaseException as exc:  # noqa: B036 - handed back to the caller, who re-raises
            self.error = exc
        finally:
            self.done.set()


class InferenceWorker:
    """
    One thread that does all of the node's torch work: building, warm-up, windows.

    The timer asks :meth:`idle` before cutting a window, so a window is never
    cut only to be dropped; when inference is slower than the stride the
    ticks in between are counted as ``busy`` skips.

    The model is loaded and warmed up here too (:meth:`call`), not on the
    executor's thread: every thread that runs a torch op in parallel gets a
    team of OpenMP threads of its own, and once libgomp manages more threads
    than there are cores it stops spinning between parallel regions and
    sleeps instead. Measured on 2 cores: a bf16 window took 60 ms instead
    of 47 ms, with the second core idle 45 % of the time, as soon as the
    main thread had run one parallel op before the inference thread.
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

    def call(self, fn):
        """Run ``fn()`` on the inference thread; return its value or raise its exception."""
        job = _Call(fn)
        self._idle.clear()
        self._queue.put(job)
        job.done.wait()
        if job.error is not None:
            raise job.error
        return job.value

    def _loop(self):
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                item() if isinstance(item, _Call) else self._run(item)
            finally:
                self._idle.set()

    def stop(self, timeout=STOP_TIMEOUT_SEC):
        """Drop a queued window, let the one in progress finish (``timeout`` s), end the thread."""
        while True:
            try:
                self._queue.put_nowait(None)
                break
            except queue.Full:
                try:
                    self._queue.get_nowait()
                except queue.Empty:
                    pass
        self._thread.join(timeout)


class RecognizerNode(Node):
    """Online action recognition for one camera: see README, "Topic contract"."""

    def __init__(self, **kwargs):
        super().__init__('recognizer', **kwargs)
        #: Steady clock of arrival times, silence and ages (seconds); tests may replace it.
        self.steady = time.monotonic
        self._closing = False
        try:
            for param in PARAMS:
                self.declare_parameter(param.name, declared_default(param), descriptor(param))
        except ParameterException as exc:
            self.destroy_node()
            raise StartupError(f'bad parameter: {exc}') from None
        p = {param.name: read_value(self, param) for param in PARAMS}

        self.worker = InferenceWorker(self.run_window)
        try:
            self.core = self.worker.call(lambda: build_recognizer(p, no_model=NO_MODEL_HELP))
        except ValueError as exc:  # CheckpointError is a ValueError
            self.destroy_node()
            raise StartupError(_with_param_hint(str(exc))) from None
        except BaseException:
            self.destroy_node()
            raise
        config, meta = self.core.config, self.core.meta
        backend, checkpoint_id = self.core.backend, self.core.checkpoint_id
        self.lock = threading.Lock()
        self.rejected = Counter()
        self.skipped = Counter()
        self.received = Counter()
        self.windows = 0
        self.resets = Counter()  # 'topic/reason' -> buffer resets (stamps jumped)
        self.object_silent_episodes = 0
        self._objects_silent = False
        self._last_objects_received = None
        self._last_skeletons_received = None
        self._max_stamp_ahead = p['max_stamp_ahead_sec']
        self.diagnostics = Diagnostics(self.get_fully_qualified_name().lstrip('/'),
                                       now=self.steady())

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

        self.pub_diagnostics = self.create_publisher(
            DiagnosticArray, '/diagnostics',
            QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE))

        if p['warmup']:
            t0 = time.perf_counter()
            try:
                self.worker.call(self.core.warmup)
            except Exception as exc:  # noqa: BLE001 - one line for the user, not a traceback
                self.destroy_node()
                raise StartupError(f'warm-up inference failed: {exc!r}') from None
            self.get_logger().info(f'warm-up inference {1e3 * (time.perf_counter() - t0):.0f} ms')
        # [bags] sim time: see tick_period() and on_timer.
        self._sim_tick = None
        # Live: the tick's window may be cut on the arrival of its last frame (see _cut_early).
        self._early = False
        self._early_enabled = p['early_cut']
        self._frame_period = None
        self.timer = self.create_timer(self.tick_period(config.stride_sec), self.on_timer)
        # Steady clock: the report keeps coming while sim time is paused or jumps.
        self.diagnostics_timer = self.create_timer(
            p['diagnostics_period_sec'], self.publish_diagnostics,
            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'model {checkpoint_id} ({meta.modality}, {len(meta.class_names)} classes, '
            f'clip {meta.clip_len}x{meta.heatmap_size[0]}x{meta.heatmap_size[1]}, '
            f'objects {self.core.object_mode}), backend {backend.describe()}, '
            f'window {config.window_sec} s every {config.stride_sec} s')

    # -- input callbacks -----------------------------------------------------------------------
    def on_skeletons(self, msg):
        """Parse and push one skeleton frame; bad messages are counted and dropped whole."""
        try:
            cfg = self.core.config
            frame = skeletons_from_cloud(msg, num_joints=len(self.core.meta.joint_names),
                                         image_size=(cfg.image_width, cfg.image_height),
                                         received=self.steady())
            self._check_stamp('skeletons', frame.stamp)
            with self.lock:
                reset = self.core.add_skeletons(frame)
                self.received['skeletons'] += 1
                last, self._last_skeletons_received = self._last_skeletons_received, frame.received
        except CloudError as exc:
            self._reject('skeletons', exc)
            return
        except Exception as exc:  # noqa: BLE001 - a callback must never raise
            self._reject('skeletons', exc, reason='internal')
            return
        if reset:
            self._note_reset('skeletons', reset)
        if last is not None and 0.0 < frame.received - last < 1.0:
            period = self._frame_period or frame.received - last
            self._frame_period = 0.9 * period + 0.1 * (frame.received - last)
        self._cut_early()

    def on_objects(self, msg):
        """Parse and buffer one object message; bad messages are counted and dropped whole."""
        try:
            cfg = self.core.config
            objects = objects_from_cloud(msg, num_classes=len(self.core.meta.object_classes),
                                         image_size=(cfg.image_width, cfg.image_height),
                                         received=self.steady())
            self._check_stamp('objects', objects.stamp)
            with self.lock:
                reset = self.core.add_objects(objects)
                self.received['objects'] += 1
                self._last_objects_received = objects.received
        except CloudError as exc:
            self._reject('objects', exc)
            return
        except Exception as exc:  # noqa: BLE001 - a callback must never raise
            self._reject('objects', exc, reason='internal')
            return
        if reset:
            self._note_reset('objects', 'backwards')
        if self._objects_silent:
            self._objects_silent = False
            self.get_logger().info('object stream is back: object channels restored')
        self._cut_early()

    def _check_stamp(self, kind, stamp):
        """
        Reject a stamp too far ahead of the node clock (a broken producer clock).

        Accepting it would jump the window into the future and the next good
        frame would reset it, so one bad stamp would cost every frame held.
        An unset clock (sim time before the first /clock) checks nothing.
        """
        ahead = self._max_stamp_ahead
        if not ahead:
            return
        now = self.get_clock().now().nanoseconds * 1e-9
        if now > 0 and stamp > now + ahead:
            raise CloudError(kind, 'header.stamp', f'{stamp:.3f}', 'stamp',
                             f'{stamp - now:.0f} s ahead of the node clock '
                             f'(max_stamp_ahead_sec = {ahead:g})')

    def _note_reset(self, topic, reason):
        with self.lock:
            self.resets[f'{topic}/{reason}'] += 1
            count = self.resets[f'{topic}/{reason}']
        if reason == 'backwards':
            what = 'window' if topic == 'skeletons' else 'object buffer'
            self.get_logger().info(
                f'{topic} stamps went back by more than 1 s (bag loop or clock reset): '
                f'{what} reset ({count} so far)', throttle_duration_sec=1.0)
        else:
            self.get_logger().debug(f'{topic} window reset ({reason})')

    def _reject(self, topic, exc, reason=None):
        reason = reason or getattr(exc, 'reason', 'invalid')
        with self.lock:
            self.rejected[(topic, reason)] += 1
        if reason == 'internal':
            self.get_logger().error(f'{topic} message dropped on an internal error: {exc!r}',
                                    throttle_duration_sec=5.0)
        else:
            self.get_logger().warning(f'rejected {topic} message: {exc}',
                                      throttle_duration_sec=5.0)

    def _skip(self, reason):
        with self.lock:
            self.skipped[reason] += 1

    # -- inference -------------------------------------------------------------------------------
    def on_timer(self):
        """Cut the window if it is ready and the worker is free; never raises."""
        try:
            self._check_object_stream()
            # [bags] Under sim time the tick's grid point (a multiple of the stride, however late
            # the callback runs) cuts the window, as infer-bag does (see Recognizer.snapshot).
            # The timer runs SIM_SUBTICKS times per stride and each grid point is cut once, so
            # ticks stay on the grid after a backwards clock jump (bag loop), where rclpy re-arms
            # the timer one period after the jump, off the grid.
            now = None
            if self.get_parameter('use_sim_time').value:
                stride = self.core.config.stride_sec
                clock = self.get_clock().now().nanoseconds * 1e-9
                now = math.floor(clock / stride + 1e-6) * stride
                if now == self._sim_tick:
                    return
                self._sim_tick = now
            # [/bags]
            elif self._early:
                self._early = False  # this tick's window went out already (see _cut_early)
                return
            if not self.worker.idle():
                self._skip('busy')
                return
            with self.lock:
                snap, why = self.core.snapshot(now)
            if snap is None:
                self._skip(why)
                return
            self.worker.submit(snap)
        except Exception as exc:  # noqa: BLE001 - keep recognizing after a bad window
            self._skip('error')
            self.get_logger().error(f'window failed: {exc!r}', throttle_duration_sec=5.0)

    def _cut_early(self):
        """
        Cut the next tick's window now if the frames it would hold are all in (live only).

        A tick comes at a random phase to the frames: on average half a frame
        period (up to a whole one) after the newest frame arrived, which is
        added to every result's latency. When the next tick is due within
        about one frame period (1.1 estimated periods of skeleton arrivals:
        frames that come just after the ticks must count too, jitter and
        all) and the newest frame has its objects (or none are expected), the
        tick would cut this window, or one frame more, so it is cut now and
        the tick passes; a frame that still beats the tick goes to the next
        window. Under sim time windows stay on the tick grid (see on_timer).
        """
        try:
            if (not self._early_enabled or self._early or not self._frame_period
                    or not self.worker.idle() or self.get_parameter('use_sim_time').value):
                return
            wait = self.timer.time_until_next_call()
            # An overdue timer (wait <= 0) is about to run: let the tick cut.
            if wait is None or not 0 < wait * 1e-9 < 1.1 * self._frame_period:
                return
            with self.lock:
                newest = self.core.window.newest_stamp
                objects = self.core.sync.newest_stamp
                # The objects of the newest frame, not of the one before (the slop may be wider
                # than a frame period).
                near = min(self.core.config.sync_slop, 0.5 * self._frame_period)
                complete = (self.core.meta.modality == 'skeleton' or self._objects_silent
                            or (newest is not None and objects is not None
                                and objects >= newest - near))
                if not complete:
                    return
                snap, _ = self.core.snapshot()
            if snap is not None:  # else the tick cuts (or skips, and says why) as usual
                self._early = True
                self.worker.submit(snap)
        except Exception as exc:  # noqa: BLE001 - the tick will try again
            self.get_logger().error(f'early window failed: {exc!r}', throttle_duration_sec=5.0)

    def run_window(self, snap):
        """Encode, classify and publish one window (inference thread); never raises."""
        if self._closing:
            return
        try:
            t0 = time.perf_counter()
            result = self.core.run(snap)
            run_ms = 1e3 * (time.perf_counter() - t0)
            result['latency_ms'] = round(1e3 * (self.steady() - snap.newest_received), 3)
            if self._closing:  # shutting down: the publishers may be gone
                return
            self.pub_action.publish(String(data=result['label']))
            self.pub_result.publish(String(data=json.dumps(result)))
            with self.lock:
                self.windows += 1
            self.diagnostics.record_window(run_ms, result['latency_ms'])
        except Exception as exc:  # noqa: BLE001 - keep recognizing after a bad window
            if self._closing:
                return
            self._skip('error')
            self.get_logger().error(f'inference failed: {exc!r}', throttle_duration_sec=5.0)

    def destroy_node(self):
        """Stop the inference thread before the node's entities go away."""
        self._closing = True
        if hasattr(self, 'worker'):
            self.worker.stop()
        return super().destroy_node()

    def _check_object_stream(self):
        """Enter a silent-object episode (warned once) when objects stop while skeletons flow."""
        if self.core.meta.modality == 'skeleton':
            return
        last = self._last_objects_received
        timeout = self.get_parameter('object_timeout_sec').value
        silent = last is None or self.steady() - last > timeout
        if silent and not self._objects_silent and self.received['skeletons']:
            self._objects_silent = True
            self.object_silent_episodes += 1
            self.get_logger().warning(
                f'object stream silent for more than {timeout} s: recognizing from skeletons '
                'only until objects come back')

    # -- diagnostics -----------------------------------------------------------------------------
    def node_state(self):
        """Return a consistent copy of the counters for the health report."""
        now = self.steady()
        cfg = self.core.config

        def age(last):
            return None if last is None else now - last
        with self.lock:
            return NodeState(
                received=dict(self.received), rejected=dict(self.rejected),
                skipped=dict(self.skipped), windows=self.windows, resets=dict(self.resets),
                skeleton_age=age(self._last_skeletons_received),
                object_age=age(self._last_objects_received),
                objects_used=self.core.meta.modality != 'skeleton',
                objects_silent=self._objects_silent,
                silent_episodes=self.object_silent_episodes,
                object_timeout_sec=self.get_parameter('object_timeout_sec').value,
                object_mode=self.core.object_mode, stride_sec=cfg.stride_sec,
                window_sec=cfg.window_sec, min_frames=cfg.min_frames)

    def publish_diagnostics(self):
        """Publish the health report on /diagnostics; never raises."""
        try:
            self._check_object_stream()
            statuses = self.diagnostics.report(self.steady(), self.node_state())
            msg = DiagnosticArray()
            msg.header.stamp = self.get_clock().now().to_msg()
            hardware_id = self.get_fully_qualified_name()
            msg.status = [
                DiagnosticStatus(level=bytes([s.level]), name=s.name, message=s.message,
                                 hardware_id=hardware_id,
                                 values=[KeyValue(key=k, value=v) for k, v in s.values])
                for s in statuses]
            self.pub_diagnostics.publish(msg)
        except Exception as exc:  # noqa: BLE001 - a timer must never raise
            self.get_logger().error(f'diagnostics failed: {exc!r}', throttle_duration_sec=5.0)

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
        for param in params:
            if param.name == 'max_stamp_ahead_sec':
                self._max_stamp_ahead = float(param.value)
            elif param.name == 'early_cut':
                self._early_enabled = bool(param.value)
        changes = {p.name: p.value for p in params if p.name in CORE_PARAMS}
        if not changes:
            return
        with self.lock:
            self.core.reconfigure(**changes)
        if 'stride_sec' in changes:
            self.timer.cancel()
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(self.tick_period(changes['stride_sec']),
                                           self.on_timer)
        self.get_logger().info(f'parameters changed: {changes}')

    def tick_period(self, stride):
        """[bags] Return the stride timer's period: finer under sim time (see on_timer)."""
        return stride / SIM_SUBTICKS if self.get_parameter('use_sim_time').value else stride


def _with_param_hint(text):
    """Name the parameter behind a checkpoint expectation the model contradicts."""
    for key, name in EXPECT_PARAMS.items():
        if f': {key} is ' in text and text.endswith(' is required'):
            return f'{text} by parameter {name}'
    return text


def main(args=None):
    """Run the node until Ctrl-C / SIGTERM; exit 2 with one line if it cannot start."""
    retain_freed_memory()  # this process is the node's own (see the function)
    try:
        rclpy.init(args=args)
    except RCLError as exc:  # malformed --ros-args: rcl's own message, without a traceback
        print(f'recognizer: cannot start: bad --ros-args: {str(exc).split(", at ")[0]}',
              file=sys.stderr)
        return 2
    # Made before the node, whose last start-up line tells users (and tests) it is up: a
    # signal right after that line must not land inside the executor's constructor.
    executor = SingleThreadedExecutor()
    try:
        node = RecognizerNode()
    except StartupError as exc:
        print(f'recognizer: cannot start: {exc}', file=sys.stderr)
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()  # Ctrl-C / SIGTERM while loading: stop quietly
        return 0
    except Exception:
        if rclpy.ok():
            raise  # a bug: keep the traceback
        # SIGINT/SIGTERM during start-up shut the context down under the constructor.
        return 0
    try:
        executor.add_node(node)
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
