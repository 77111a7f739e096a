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
model; ``shutdown`` works from every state. A request the current state
does not offer is answered ``success: false`` with one log line and changes
nothing (:class:`~skobj_ros.nodes.lifecycle.GuardedLifecycleNode`).
``autostart`` (default true) runs configure + activate at start.
"""

from dataclasses import fields
import gc
import json
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.task import Future
from sensor_msgs.msg import Image, PointCloud2
from skobj_ros.core.cameras import build_cameras
from skobj_ros.core.debug_image import result_image
from skobj_ros.core.diagnostics import Diagnostics, parameters_status
from skobj_ros.core.inputs import InputMonitor
from skobj_ros.core.recognizer import RecognizerConfig
from skobj_ros.core.scheduler import Scheduler
from skobj_ros.core.worker import InferenceWorker
from skobj_ros.messages import topics
from skobj_ros.messages.images import image_msg
from skobj_ros.messages.qos import input_profile, QosSpec, rclpy_profile
from skobj_ros.nodes.diagnostics_msg import to_diagnostic_array
from skobj_ros.nodes.lifecycle import GuardedLifecycleNode
from skobj_ros.nodes.params import check_value, declare_all, fixed_now, read_all
from skobj_ros.nodes.runner import log_rejected, StartupError
from std_msgs.msg import String

#: Parameters that map one-to-one onto RecognizerConfig fields.
CORE_PARAMS = tuple(f.name for f in fields(RecognizerConfig))

NO_MODEL_HELP = (
    'no model: model_path is empty and this install has no bundled default model. '
    'Train one with `python -m skobj_ros train ...`, or for a bring-up with random weights run '
    '`python -m skobj_ros make-checkpoint /tmp/random.safetensors` and pass '
    '`-p model_path:=/tmp/random.safetensors`.')

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE

RELIABLE_OUT = rclpy_profile(QosSpec(depth=100))


class RecognizerNode(GuardedLifecycleNode):
    """Online action recognition for one camera: see README, "Topic contract"."""

    def __init__(self, **kwargs):
        super().__init__('recognizer', **kwargs)
        #: Steady clock of arrival times, silence and ages (seconds); tests may replace it.
        self.steady = time.monotonic
        #: Done once the node has shut down (the lifecycle ``shutdown`` transition).
        self.finished = Future()
        self.core = self.cams = self.scheduler = self.timer = self.inputs = None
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
        else:
            self.get_logger().info(f'waiting unconfigured: call '
                                   f'{self.get_fully_qualified_name()}/change_state configure')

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
            #: Every camera's recognizer (one, unnamed, without ``cameras``); self.core is the
            #: first camera's, whose settings, model and backend they all share.
            cams, warmup_ms = build_cameras(p, NO_MODEL_HELP, self.worker.call)
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        if warmup_ms is not None:
            self.get_logger().info(f'warm-up inference {warmup_ms:.0f} ms')
        core = cams.first
        self.core, self.cams, self.lock = core, cams, threading.Lock()
        # Several cameras: the tick cuts every camera's window, and they go out together in
        # one batch (no early cut of one camera's window).
        self.scheduler = Scheduler(cams if cams.multi else core, self.lock,
                                   sim_time=self.sim_time(),
                                   early_cut=p['early_cut'] and not cams.multi)
        # A fresh configure starts a fresh count and health report.
        self.inputs = InputMonitor(cams.cores, self.lock)
        self.diagnostics = Diagnostics(self.get_fully_qualified_name().lstrip('/'),
                                       now=self.steady())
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
        self.pub_fused = None
        if cams.multi:
            self.pub_fused = (
                self.create_lifecycle_publisher(String, topics.ACTION_FUSED, RELIABLE_OUT),
                self.create_lifecycle_publisher(String, topics.ACTION_RESULT_FUSED,
                                                RELIABLE_OUT))
        # A picture per window: keep only the newest (a slow viewer must not queue them).
        self.pub_debug = self.create_lifecycle_publisher(Image, topics.DEBUG_IMAGE,
                                                         rclpy_profile(QosSpec(depth=1)))
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                     RELIABLE_OUT)
        # Steady clock: the report keeps coming while sim time is paused or jumps.
        self.diagnostics_timer = self.create_timer(
            p['diagnostics_period_sec'], self.publish_diagnostics,
            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(cams.describe())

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

    def sim_time(self):
        """Return whether the node runs on /clock (use_sim_time)."""
        return bool(self.get_parameter('use_sim_time').value)

    # -- input callbacks -----------------------------------------------------------------------
    def on_skeletons(self, msg, camera=''):
        """Take one skeleton cloud of ``camera`` (subscription callback)."""
        self.on_input('skeletons', msg, camera)

    def on_objects(self, msg, camera=''):
        """Take one object cloud of ``camera`` (subscription callback)."""
        self.on_input('objects', msg, camera)

    def on_input(self, kind, msg, camera=''):
        """Hand one cloud to the input monitor and log what it did; bad ones are dropped whole."""
        ahead = self.params['max_stamp_ahead_sec']
        got = self.inputs.receive(kind, msg, camera, received=self.steady(), max_ahead=ahead,
                                  now=self.get_clock().now().nanoseconds * 1e-9 if ahead else 0)
        if not got.accepted:
            log_rejected(self.get_logger(), kind, got.error, got.reason)
            return
        if got.reset == 'backwards':
            what = 'window' if kind == 'skeletons' else 'object buffer'
            self.get_logger().info(
                f'{kind} stamps went back by more than 1 s (bag loop or clock reset): '
                f'{what} reset ({got.resets} so far)', throttle_duration_sec=1.0)
        elif got.reset:
            self.get_logger().debug(f'{kind} window reset ({got.reset})')
        if kind == 'skeletons':
            self.scheduler.frame_arrived(got.frame.received)
        if got.objects_back:
            self.get_logger().info('object stream is back: object channels restored')
        self.cut_early()

    # -- inference -------------------------------------------------------------------------------
    def on_timer(self):
        """Cut the window if the scheduler says so; never raises."""
        try:
            self._check_object_stream()
            clock = self.get_clock().now().nanoseconds * 1e-9
            snap, why = self.scheduler.tick(clock, self.worker.idle())
            if snap is not None:
                self.worker.submit(snap)  # several cameras: their windows, one batch
            # Several cameras: those without a window this tick count too.
            self.inputs.count_tick(snap, why, self.cams.last_skipped)
        except Exception as exc:  # noqa: BLE001 - keep recognizing after a bad window
            self.inputs.skip('error')
            self.get_logger().error(f'window failed: {exc!r}', throttle_duration_sec=5.0)

    def cut_early(self):
        """Send the next tick's window now if its frames are all in (Scheduler.cut_early)."""
        if not self.active:
            return
        try:
            wait = self.timer.time_until_next_call()
            snap = self.scheduler.cut_early(None if wait is None else wait * 1e-9,
                                            self.worker.idle(), self.inputs.objects_expected)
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
            out, fused, imgs, run_ms, latency = self.cams.run_tick(snap, debug, self.steady)
            if self._closing or not self.active:  # shutting down: the publishers may be gone
                return
            for cam, result in out:
                pub_action, pub_result = self.publishers_by_camera[cam]
                pub_action.publish(String(data=result['smoothed_label']))
                pub_result.publish(String(data=json.dumps(result)))
            if fused is not None:
                self.pub_fused[0].publish(String(data=fused['label']))
                self.pub_fused[1].publish(String(data=json.dumps(fused)))
            self.inputs.count_windows(len(out))
            self.diagnostics.record_window(run_ms, latency)
            self.check_keep_up()
            if debug:  # the first window of the tick (with several cameras: the first camera's)
                self.publish_debug_image(out[0][1], imgs)
        except Exception as exc:  # noqa: BLE001 - keep recognizing after a bad window
            if self._closing:
                return
            self.inputs.skip('error')
            self.get_logger().error(f'inference failed: {exc!r}', throttle_duration_sec=5.0)

    def check_keep_up(self):
        """Log once (per stride) when the median window time exceeds the stride."""
        line = self.diagnostics.keep_up_line(self.core.config.stride_sec,
                                             self.params['num_threads'], len(self.cams.names))
        if line:
            self.get_logger().warning(line)

    def publish_debug_image(self, result, imgs):
        """Publish the window's picture, stamped with the window's end (inference thread)."""
        self.pub_debug.publish(image_msg(result_image(imgs, self.core.meta, result), 'bgr8',
                                         result['stamp'], frame_id='skobj_debug'))
        self.inputs.count_debug_image()

    def destroy_node(self):
        """Stop the inference thread before the node's entities go away."""
        self._closing = True
        self.active = False
        if hasattr(self, 'worker'):
            self.worker.stop()
        return super().destroy_node()

    def _check_object_stream(self):
        """Warn once when a silent-object episode starts (objects stop while skeletons flow)."""
        timeout = self.params['object_timeout_sec']
        if self.inputs.check_objects(self.steady(), timeout):
            self.get_logger().warning(f'object stream silent for more than {timeout} s: '
                                      'recognizing from skeletons only until objects come back')

    # -- diagnostics -----------------------------------------------------------------------------
    def health_report(self):
        """Return the /diagnostics statuses for the period since the previous report."""
        self._check_object_stream()
        now = self.steady()
        statuses = self.diagnostics.report(
            now, self.inputs.state(now, self.params['object_timeout_sec']))
        statuses.append(parameters_status(self.diagnostics.prefix, self.unknown_parameters))
        return statuses

    def publish_diagnostics(self):
        """Publish the health report on /diagnostics; never raises."""
        try:
            self.pub_diagnostics.publish(to_diagnostic_array(
                self.health_report(), self.get_clock().now().to_msg(),
                self.get_fully_qualified_name()))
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


def main(args=None):
    """Run the node (:func:`skobj_ros.nodes.entry.recognizer`: cheap checks first)."""
    from skobj_ros.nodes.entry import recognizer
    return recognizer(args)


if __name__ == '__main__':
    sys.exit(main())
