"""
The ``recognizer`` node: skeleton + object clouds in, action labels out.

A lifecycle node that only wires topics, parameters, timers and services to
the ROS-free core: :class:`~skobj_ros.core.recognizer.Recognizer` (windows,
encoder, model), :class:`~skobj_ros.core.scheduler.Scheduler` (when a window
is cut) and :class:`~skobj_ros.core.worker.InferenceWorker` (the one thread
that runs torch). Subscriptions and the stride timer run on the executor;
the timer only copies the window out and hands it to the inference thread,
which encodes, classifies and publishes. A slow window therefore never
blocks the subscriptions (torch releases the GIL while it computes), and no
executor thread pool is needed: rclpy's MultiThreadedExecutor busy-polls
and, on a 2-core machine, starves torch's own threads (measured: 30 ms
windows took 1-7 s under it).

Lifecycle (README, "Lifecycle"): ``configure`` reads the parameters, loads
and checks the model and warms up; ``activate`` starts the stride timer and
the result publishers; ``deactivate`` stops both; ``cleanup`` frees the
model; ``shutdown`` works from every state. ``autostart`` (default true) runs
configure + activate at start.
"""

from collections import Counter
from dataclasses import fields
import gc
import json
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import Image, PointCloud2
from skobj_ros.core.cameras import CameraSet
from skobj_ros.core.debug_image import top_k, window_image
from skobj_ros.core.diagnostics import Diagnostics, KeepUpCheck, NodeState
from skobj_ros.core.memory import retain_freed_memory
from skobj_ros.core.recognizer import build_recognizer, RecognizerConfig
from skobj_ros.core.scheduler import Scheduler
from skobj_ros.core.worker import InferenceWorker
from skobj_ros.messages import topics
from skobj_ros.messages.clouds import objects_from_cloud, skeletons_from_cloud
from skobj_ros.messages.errors import CloudError
from skobj_ros.messages.images import image_msg
from skobj_ros.messages.qos import input_profile
from skobj_ros.networks.provenance import training_summary
from skobj_ros.nodes.diagnostics_msg import to_diagnostic_array
from skobj_ros.nodes.params import check_value, declare_all, fixed_now, read_all
from skobj_ros.nodes.runner import reject_input, run_node
from std_msgs.msg import String

#: Parameters that map one-to-one onto RecognizerConfig fields.
CORE_PARAMS = tuple(f.name for f in fields(RecognizerConfig))

NO_MODEL_HELP = (
    'no model: model_path is empty and this install has no bundled default model. '
    'Train one with `python -m skobj_ros train ...`, or for a bring-up with random weights run '
    '`python -m skobj_ros make-checkpoint /tmp/random.safetensors` and pass '
    '`-p model_path:=/tmp/random.safetensors`.')

#: Checkpoint fields checked at configure against the parameters that set them.
EXPECT_PARAMS = {'class_names': 'expected_classes', 'object_classes': 'expected_object_classes'}

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE

RELIABLE_OUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                          reliability=ReliabilityPolicy.RELIABLE)


class StartupError(RuntimeError):
    """The node cannot start (or configure); the message is one line for the user."""


class RecognizerNode(LifecycleNode):
    """Online action recognition for one camera: see README, "Topic contract"."""

    def __init__(self, **kwargs):
        super().__init__('recognizer', **kwargs)
        #: Steady clock of arrival times, silence and ages (seconds); tests may replace it.
        self.steady = time.monotonic
        #: Done once the node has shut down (the lifecycle ``shutdown`` transition).
        self.finished = Future()
        self.core = self.cams = self.scheduler = self.timer = None
        self.active = self._closing = self._quiet = False
        try:
            self.params = declare_all(self)
        except ValueError as exc:
            self.destroy_node()
            raise StartupError(exc) from None
        self.worker = InferenceWorker(self.run_window)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.after_set_parameters)
        if self.params['autostart']:
            self.autostart()

    def autostart(self):
        """Configure and activate now; on failure destroy the node and raise StartupError."""
        self._quiet = True  # the caller reports a failure (main: one line, exit 2)
        try:
            if self.trigger_configure() != SUCCESS:
                raise self.configure_error
            if self.trigger_activate() != SUCCESS:
                raise StartupError('activation failed')
        except BaseException:
            self.destroy_node()
            raise
        finally:
            self._quiet = False

    # -- lifecycle -------------------------------------------------------------------------------
    def on_configure(self, state):
        """Read the parameters, load and check the model, build the backend, warm up."""
        self.configure_error = None
        try:
            self.configure()
        except Exception as exc:  # noqa: BLE001 - the transition fails, the node stays up
            self.release()
            self.configure_error = exc
            if not self._quiet:
                self.get_logger().error(f'configure failed: {exc}')
            return FAILURE
        return SUCCESS

    def on_activate(self, state):
        """Start the stride timer and the result publishers."""
        self.scheduler.restart()
        self.timer = self.create_timer(self.scheduler.tick_period(), self.on_timer)
        self.active = True
        if not self._quiet:
            self.get_logger().info('activated: publishing results')
        return super().on_activate(state)

    def on_deactivate(self, state):
        """Stop cutting windows; a window in flight finishes unpublished."""
        self.stop_publishing()
        self.get_logger().info('deactivated: no results until activated again')
        return super().on_deactivate(state)

    def on_cleanup(self, state):
        """Free the model and every topic; back to unconfigured."""
        self.release()
        self.get_logger().info('cleaned up: model freed')
        return super().on_cleanup(state)

    def on_shutdown(self, state):
        """Stop everything, from any state; ``finished`` completes."""
        self.release()
        if not self.finished.done():
            self.finished.set_result(True)
        return super().on_shutdown(state)

    def on_error(self, state):
        """Drop what a failed transition left; back to unconfigured."""
        self.release()
        return super().on_error(state)

    def configure(self):
        """Build the recognizer and its topics from the parameters; raise StartupError."""
        p = self.params = read_all(self)
        try:
            core = self.worker.call(lambda: build_recognizer(p, no_model=NO_MODEL_HELP))
        except ValueError as exc:  # CheckpointError is a ValueError
            raise StartupError(_with_param_hint(str(exc))) from None
        if p['warmup']:
            t0 = time.perf_counter()
            try:
                self.worker.call(core.warmup)
            except Exception as exc:  # noqa: BLE001 - one line for the user, not a traceback
                raise StartupError(f'warm-up inference failed: {exc!r}') from None
            self.get_logger().info(f'warm-up inference {1e3 * (time.perf_counter() - t0):.0f} ms')
        try:
            #: Every camera's recognizer (one, unnamed, without ``cameras``); self.core is the
            #: first camera's, whose settings, model and backend they all share.
            cams = CameraSet(core, p['cameras'])
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.core, self.cams, self.lock = core, cams, threading.Lock()
        # Several cameras: the tick cuts every camera's window, and they go out together in
        # one batch (no early cut of one camera's window).
        self.scheduler = Scheduler(cams if cams.multi else core, self.lock,
                                   sim_time=self.sim_time(),
                                   early_cut=p['early_cut'] and not cams.multi)
        self.keep_up = KeepUpCheck()
        self.reset_counters()
        qos_in = input_profile(p['qos'], p['qos_depth'])
        self.subscriptions_by_camera, self.publishers_by_camera = {}, {}
        for cam in cams.names:
            names = topics.camera_topics(cam)
            self.subscriptions_by_camera[cam] = (
                self.create_subscription(PointCloud2, names.skeletons,
                                         lambda msg, c=cam: self.on_skeletons(msg, c), qos_in),
                self.create_subscription(PointCloud2, names.objects,
                                         lambda msg, c=cam: self.on_objects(msg, c), qos_in))
            self.publishers_by_camera[cam] = (
                self.create_lifecycle_publisher(String, names.action, RELIABLE_OUT),
                self.create_lifecycle_publisher(String, names.action_result, RELIABLE_OUT))
        self.sub_skeletons, self.sub_objects = self.subscriptions_by_camera[cams.names[0]]
        self.pub_action, self.pub_result = self.publishers_by_camera[cams.names[0]]
        self.pub_fused = None
        if cams.multi:
            self.pub_fused = (
                self.create_lifecycle_publisher(String, topics.ACTION_FUSED, RELIABLE_OUT),
                self.create_lifecycle_publisher(String, topics.ACTION_RESULT_FUSED,
                                                RELIABLE_OUT))
        # A picture per window: keep only the newest (a slow viewer must not queue them).
        self.pub_debug = self.create_lifecycle_publisher(
            Image, topics.DEBUG_IMAGE, QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                                  reliability=ReliabilityPolicy.RELIABLE))
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                     RELIABLE_OUT)
        # Steady clock: the report keeps coming while sim time is paused or jumps.
        self.diagnostics_timer = self.create_timer(
            p['diagnostics_period_sec'], self.publish_diagnostics,
            clock=Clock(clock_type=ClockType.STEADY_TIME))
        meta, config = core.meta, core.config
        self.get_logger().info(
            f'model {core.checkpoint_id} ({meta.modality}, {len(meta.class_names)} classes, '
            f'{meta.model_type} {meta.input_text}, '
            f'objects {core.object_mode}, persons {core.person_selection}), backend '
            f'{core.backend.describe()}, window {config.window_sec} s every '
            f'{config.stride_sec} s'
            + (f', cameras {list(cams.names)} (one batch per tick, fused on action_fused)'
               if cams.multi else '')
            + f'; classes {list(meta.class_names)}; {training_summary(meta)}')

    def stop_publishing(self):
        """Stop the stride timer and wait out a window in flight (it is not published)."""
        self.active = False
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        if not self._closing:
            self.worker.call(lambda: None)

    def release(self):
        """Destroy the topics and timers of ``configure`` and free the model."""
        self.stop_publishing()
        if self.core is None:
            return
        for sub in (s for pair in self.subscriptions_by_camera.values() for s in pair):
            self.destroy_subscription(sub)
        pubs = [p for pair in self.publishers_by_camera.values() for p in pair]
        for pub in pubs + list(self.pub_fused or ()):
            self.destroy_lifecycle_publisher(pub)
        self.destroy_lifecycle_publisher(self.pub_debug)
        self.destroy_publisher(self.pub_diagnostics)
        self.destroy_timer(self.diagnostics_timer)
        self.core = self.cams = self.scheduler = None
        gc.collect()

    def reset_counters(self):
        """Zero what the health report counts (a fresh configure starts a fresh report)."""
        self.rejected, self.skipped, self.received = Counter(), Counter(), Counter()
        self.resets = Counter()  # 'topic/reason' -> buffer resets (stamps jumped)
        self.windows = self.object_silent_episodes = self.debug_images = 0
        self._objects_silent = False
        self._last_objects_received = self._last_skeletons_received = None
        self.diagnostics = Diagnostics(self.get_fully_qualified_name().lstrip('/'),
                                       now=self.steady())

    def sim_time(self):
        """Return whether the node runs on /clock (use_sim_time)."""
        return bool(self.get_parameter('use_sim_time').value)

    # -- input callbacks -----------------------------------------------------------------------
    def on_skeletons(self, msg, camera=''):
        """Parse and push one skeleton frame; bad messages are counted and dropped whole."""
        try:
            core = self.cams.cores[camera]
            cfg = self.core.config
            frame = skeletons_from_cloud(msg, num_joints=len(self.core.meta.joint_names),
                                         image_size=(cfg.image_width, cfg.image_height),
                                         received=self.steady())
            self._check_stamp('skeletons', frame.stamp)
            with self.lock:
                reset = core.add_skeletons(frame)
                self.received['skeletons'] += 1
                self._last_skeletons_received = frame.received
        except CloudError as exc:
            self._reject('skeletons', exc)
            return
        except Exception as exc:  # noqa: BLE001 - a callback must never raise
            self._reject('skeletons', exc, reason='internal')
            return
        if reset:
            self._note_reset('skeletons', reset)
        self.scheduler.frame_arrived(frame.received)
        self.cut_early()

    def on_objects(self, msg, camera=''):
        """Parse and buffer one object message; bad messages are counted and dropped whole."""
        try:
            core = self.cams.cores[camera]
            cfg = self.core.config
            objects = objects_from_cloud(msg, num_classes=len(self.core.meta.object_classes),
                                         image_size=(cfg.image_width, cfg.image_height),
                                         received=self.steady())
            self._check_stamp('objects', objects.stamp)
            with self.lock:
                reset = core.add_objects(objects)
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
        self.cut_early()

    def _check_stamp(self, kind, stamp):
        """
        Reject a stamp too far ahead of the node clock (a broken producer clock).

        Accepting it would jump the window into the future and the next good
        frame would reset it, so one bad stamp would cost every frame held.
        An unset clock (sim time before the first /clock) checks nothing.
        """
        ahead = self.params['max_stamp_ahead_sec']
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
        reject_input(self, topic, exc, reason)

    def _skip(self, reason):
        with self.lock:
            self.skipped[reason] += 1

    # -- inference -------------------------------------------------------------------------------
    def on_timer(self):
        """Cut the window if the scheduler says so; never raises."""
        try:
            self._check_object_stream()
            clock = self.get_clock().now().nanoseconds * 1e-9
            snap, why = self.scheduler.tick(clock, self.worker.idle())
            if snap is not None:
                self.worker.submit(snap)  # several cameras: their windows, one batch
                for reason in self.cams.last_skipped.values():
                    self._skip(reason)  # cameras without a window this tick
            elif why is not None:
                self._skip(why)
        except Exception as exc:  # noqa: BLE001 - keep recognizing after a bad window
            self._skip('error')
            self.get_logger().error(f'window failed: {exc!r}', throttle_duration_sec=5.0)

    def cut_early(self):
        """Send the next tick's window now if its frames are all in (Scheduler.cut_early)."""
        if not self.active:
            return
        try:
            wait = self.timer.time_until_next_call()
            snap = self.scheduler.cut_early(
                None if wait is None else wait * 1e-9, self.worker.idle(),
                objects_expected=(self.core.meta.modality != 'skeleton'
                                  and not self._objects_silent))
            if snap is not None:
                self.worker.submit(snap)
        except Exception as exc:  # noqa: BLE001 - the tick will try again
            self.get_logger().error(f'early window failed: {exc!r}', throttle_duration_sec=5.0)

    def run_window(self, snap):
        """Encode, classify and publish one window (inference thread); never raises."""
        if self._closing or not self.active:
            return
        try:
            # The picture costs nothing unless asked for and looked at.
            debug = self.params['debug_image'] and self.pub_debug.get_subscription_count() > 0
            # One camera: a Snapshot; several: [(camera, Snapshot)] of one tick.
            ready = snap if isinstance(snap, list) else [(self.cams.names[0], snap)]
            t0 = time.perf_counter()
            out, fused, imgs = self.cams.run(ready, keep_input=debug)
            run_ms = 1e3 * (time.perf_counter() - t0)
            if self._closing or not self.active:  # shutting down: the publishers may be gone
                return
            latency = 0.0
            for (cam, result), (_, one) in zip(out, ready):
                result['latency_ms'] = round(1e3 * (self.steady() - one.newest_received), 3)
                latency = max(latency, result['latency_ms'])
                # The first camera's are pub_action / pub_result (all of a single camera's).
                pub_action, pub_result = ((self.pub_action, self.pub_result)
                                          if cam == self.cams.names[0]
                                          else self.publishers_by_camera[cam])
                pub_action.publish(String(data=result['smoothed_label']))
                pub_result.publish(String(data=json.dumps(result)))
            if fused is not None:
                fused['latency_ms'] = latency
                self.pub_fused[0].publish(String(data=fused['label']))
                self.pub_fused[1].publish(String(data=json.dumps(fused)))
            with self.lock:
                self.windows += len(out)
            self.diagnostics.record_window(run_ms, latency)
            self.check_keep_up()
            if debug:  # the first window of the tick (with several cameras: the first camera's)
                self.publish_debug_image(out[0][1], imgs)
        except Exception as exc:  # noqa: BLE001 - keep recognizing after a bad window
            if self._closing:
                return
            self._skip('error')
            self.get_logger().error(f'inference failed: {exc!r}', throttle_duration_sec=5.0)

    def check_keep_up(self):
        """Log once (per stride) when the median window time exceeds the stride."""
        ring = self.diagnostics.inference
        p50 = ring.percentiles((50.0,))
        line = self.keep_up.check(p50 and p50[0], self.core.config.stride_sec, len(ring),
                                  self.params['num_threads'], len(self.cams.names))
        if line:
            self.get_logger().warning(line)

    def publish_debug_image(self, result, imgs):
        """Publish the window's picture, stamped with the window's end (inference thread)."""
        picture = window_image(imgs, self.core.meta.modality, top_k(result['scores']),
                               frames=result['frames'],
                               num_joints=len(self.core.meta.joint_names),
                               num_object_classes=len(self.core.meta.object_classes))
        self.pub_debug.publish(image_msg(picture, 'bgr8', result['stamp'],
                                         frame_id='skobj_debug'))
        with self.lock:
            self.debug_images += 1

    def destroy_node(self):
        """Stop the inference thread before the node's entities go away."""
        self._closing = True
        self.active = False
        if hasattr(self, 'worker'):
            self.worker.stop()
        return super().destroy_node()

    def _check_object_stream(self):
        """Enter a silent-object episode (warned once) when objects stop while skeletons flow."""
        if self.core.meta.modality == 'skeleton':
            return
        last = self._last_objects_received
        timeout = self.params['object_timeout_sec']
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
                object_timeout_sec=self.params['object_timeout_sec'],
                object_mode=self.core.object_mode, stride_sec=cfg.stride_sec,
                window_sec=cfg.window_sec, min_frames=cfg.min_frames)

    def publish_diagnostics(self):
        """Publish the health report on /diagnostics; never raises."""
        try:
            self._check_object_stream()
            statuses = self.diagnostics.report(self.steady(), self.node_state())
            self.pub_diagnostics.publish(to_diagnostic_array(
                statuses, self.get_clock().now().to_msg(), self.get_fully_qualified_name()))
        except Exception as exc:  # noqa: BLE001 - a timer must never raise
            self.get_logger().error(f'diagnostics failed: {exc!r}', throttle_duration_sec=5.0)

    # -- parameters ------------------------------------------------------------------------------
    def on_set_parameters(self, params):
        """Validate runtime changes; a rejected change leaves the old value in force."""
        changes = {}
        for param in params:
            reason = (fixed_now(param.name, configured=self.core is not None)
                      or check_value(param.name, param.value))
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            if param.name in CORE_PARAMS:
                changes[param.name] = float(param.value) \
                    if param.type_ == Parameter.Type.DOUBLE else param.value
        if changes:
            fields_now = {name: self.get_parameter(name).value for name in CORE_PARAMS}
            try:
                RecognizerConfig(**{**fields_now, **changes}).validate()
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def after_set_parameters(self, params):
        """Apply accepted changes to the core (and the timer for a new stride)."""
        self.params.update({p.name: p.value for p in params if p.name in self.params})
        if self.scheduler is None:  # unconfigured: configure reads the parameters
            return
        self.scheduler.early_cut = self.params['early_cut']
        self.scheduler.sim_time = self.sim_time()
        changes = {p.name: p.value for p in params if p.name in CORE_PARAMS}
        if not changes:
            return
        with self.lock:
            self.cams.reconfigure(**changes)
        if 'stride_sec' in changes and self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(self.scheduler.tick_period(), self.on_timer)
        self.get_logger().info(f'parameters changed: {changes}')


def _with_param_hint(text):
    """Name the parameter behind a checkpoint expectation the model contradicts."""
    for key, name in EXPECT_PARAMS.items():
        if f': {key} is ' in text and text.endswith(' is required'):
            return f'{text} by parameter {name}'
    return text


def main(args=None):
    """Run the node until Ctrl-C / SIGTERM / shutdown; exit 2 with one line if it cannot start."""
    retain_freed_memory()  # this process is the node's own (see the function)
    return run_node('recognizer', RecognizerNode, args, startup_errors=(StartupError,))


if __name__ == '__main__':
    sys.exit(main())
