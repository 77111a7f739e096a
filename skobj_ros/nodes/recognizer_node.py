"""
The ``recognizer`` node: skeleton + object clouds in, action labels out.

A lifecycle node that only wires topics, parameters, timers and services to
the ROS-free core, one :class:`~skobj_ros.core.runtime.Runtime` per configure:
:class:`~skobj_ros.core.recognizer.Recognizer` (windows, encoder, model),
:class:`~skobj_ros.core.scheduler.Scheduler` (when a window is cut), the
input monitor and the health report; and
:class:`~skobj_ros.core.worker.InferenceWorker` (the one thread that runs
torch). Subscriptions and the stride timer run on the executor;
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
nothing (:class:`~skobj_ros.nodes.lifecycle.ConfiguredLifecycleNode`).
``autostart`` (default true) runs configure + activate at start.
"""

import gc
import json
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import Image, PointCloud2
from skobj_ros.core.debug_image import result_image
from skobj_ros.core.runtime import check_core_changes, CORE_PARAMS, Runtime
from skobj_ros.core.worker import InferenceWorker
from skobj_ros.messages import topics
from skobj_ros.messages.images import image_msg
from skobj_ros.messages.qos import input_profile, QosSpec, rclpy_profile
from skobj_ros.messages.topics import nearest_topics
from skobj_ros.nodes.diagnostics_msg import to_diagnostic_array
from skobj_ros.nodes.lifecycle import ConfiguredLifecycleNode
from skobj_ros.nodes.params import check_changes, declare_all, read_all, uses_sim_time
from skobj_ros.nodes.runner import log_arrival, StartupError, watch_name
from std_msgs.msg import String

RELIABLE_OUT = rclpy_profile(QosSpec(depth=100))


class RecognizerNode(ConfiguredLifecycleNode):
    """Online action recognition for one camera: see README, "Topic contract"."""

    def __init__(self, **kwargs):
        super().__init__('recognizer', **kwargs)
        #: Steady clock of arrival times, silence and ages (seconds); tests may replace it.
        self.steady = time.monotonic
        self.runtime = self.core = self.cams = self.scheduler = self.timer = self.inputs = None
        self.active = self._closing = False
        try:
            self.params = declare_all(self)
        except ValueError as exc:
            self.destroy_node()
            raise StartupError(exc) from None
        self.worker = InferenceWorker(self.run_window)
        self.name_timer = watch_name(self, 'recognizer')
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.after_set_parameters)
        if self.params['autostart']:
            self.autostart()
        else:
            self.get_logger().info(f'waiting unconfigured: call '
                                   f'{self.get_fully_qualified_name()}/change_state configure')

    # -- lifecycle -------------------------------------------------------------------------------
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

    def configure(self):
        """Build the recognizer and its topics from the parameters; raise StartupError."""
        p = self.params = read_all(self)
        try:
            rt = Runtime(p, self.worker, uses_sim_time(self),
                         self.get_fully_qualified_name().lstrip('/'), self.steady)
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        if rt.warmup_ms is not None:
            self.get_logger().info(f'warm-up inference {rt.warmup_ms:.0f} ms')
        self.runtime, self.core, self.cams, self.lock = rt, rt.core, rt.cams, rt.lock
        self.scheduler, self.inputs, self.diagnostics = rt.scheduler, rt.inputs, rt.diagnostics
        qos_in = input_profile(p['qos'], p['qos_depth'])
        self.subscriptions_by_camera, self.publishers_by_camera = {}, {}
        for cam in rt.cams.names:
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
        if rt.cams.multi:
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
        self.get_logger().info(f'{rt.cams.describe()}; {self.topics_line()}')

    def topics_line(self):
        """Return the resolved input and output topics (after namespace and remaps), for logs."""
        ins = [s.topic_name for pair in self.subscriptions_by_camera.values() for s in pair]
        outs = [p.topic_name for pair in self.publishers_by_camera.values() for p in pair]
        outs += [p.topic_name for p in self.pub_fused or ()]
        return f'in {", ".join(ins)}; out {", ".join(outs)}'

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
        self.runtime = self.core = self.cams = self.scheduler = None
        gc.collect()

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
        got = self.runtime.receive(kind, msg, camera, self.steady(), max_ahead=ahead,
                                   now=self.get_clock().now().nanoseconds * 1e-9 if ahead else 0)
        log_arrival(self.get_logger(), kind, got)
        if got.accepted:
            self.cut_early()

    # -- inference -------------------------------------------------------------------------------
    def on_timer(self):
        """Cut the window if the scheduler says so; never raises."""
        try:
            self._check_object_stream()
            self.runtime.tick(self.get_clock().now().nanoseconds * 1e-9)
        except Exception as exc:  # noqa: BLE001 - keep recognizing after a bad window
            self.inputs.skip('error')
            self.get_logger().error(f'window failed: {exc!r}', throttle_duration_sec=5.0)

    def cut_early(self):
        """Send the next tick's window now if its frames are all in (Scheduler.cut_early)."""
        if not self.active:
            return
        try:
            wait = self.timer.time_until_next_call()
            self.runtime.cut_early(None if wait is None else wait * 1e-9)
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
            self.runtime.record_windows(len(out), run_ms, latency)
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
        line = self.runtime.keep_up_line(self.params['num_threads'])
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
        if hasattr(self, 'worker') and not self.worker.stop():
            self.get_logger().warning('a window is still running: the exit waits for it')
        return super().destroy_node()

    def _check_object_stream(self):
        """Warn once when a silent-object episode starts (objects stop while skeletons flow)."""
        line = self.runtime.object_silence_line(self.steady(), self.params['object_timeout_sec'])
        if line:
            self.get_logger().warning(line)

    # -- diagnostics -----------------------------------------------------------------------------
    def _check_inputs(self):
        """Warn once per episode when a camera's input topics brought nothing for a while."""
        cams = self.runtime.silent_inputs(self.steady(), self.params['input_warn_sec'])
        if cams:
            self.get_logger().warning(self.no_input_line(cams))

    def no_input_line(self, cams):
        """Return the warning for ``cams`` hearing nothing: their topics, the nearest published."""
        listened = [s.topic_name for c in cams for s in self.subscriptions_by_camera[c]]
        publishers = sum(self.count_publishers(t) for t in listened)
        why = (f'{publishers} publisher{"s" if publishers > 1 else ""} there, silent: check '
               f"that they publish, and their QoS against qos:={self.params['qos']}"
               if publishers else 'nothing publishes them')
        clouds = [t for t, types in self.get_topic_names_and_types()
                  if 'sensor_msgs/msg/PointCloud2' in types and t not in listened
                  and self.count_publishers(t)]
        near = nearest_topics(listened, clouds)
        hint = (f'; nearest PointCloud2 topics with a publisher: {", ".join(near)} (remap '
                f'-r {topics.camera_topics(cams[0]).skeletons}:=TOPIC, or start the node in '
                'their namespace: -r __ns:=NAMESPACE)' if near
                else '; no PointCloud2 topic has a publisher')
        return (f'no input for {self.params["input_warn_sec"]:g} s on {", ".join(listened)} '
                f'({why}){hint}')

    def health_report(self):
        """Return the /diagnostics statuses for the period since the previous report."""
        self._check_object_stream()
        self._check_inputs()
        return self.runtime.health(self.steady(), self.params['object_timeout_sec'],
                                   self.unknown_parameters)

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
        return check_changes(params, self._check_together, configured=self.core is not None)

    def _check_together(self, params):
        """Raise ValueError when the core changes with the values in force make no config."""
        check_core_changes({name: self.get_parameter(name).value for name in CORE_PARAMS},
                           {p.name: p.value for p in params})

    def after_set_parameters(self, params):
        """Apply accepted changes to the core (and the timer for a new stride)."""
        self.params.update({p.name: p.value for p in params if p.name in self.params})
        if self.runtime is None:  # unconfigured: configure reads the parameters
            return
        changes = self.runtime.apply({p.name: p.value for p in params},
                                     self.params['early_cut'], uses_sim_time(self))
        if 'stride_sec' in changes and self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(self.scheduler.tick_period(), self.on_timer)
        if changes:
            self.get_logger().info(f'parameters changed: {changes}')


def main(args=None):
    """Run the node (:func:`skobj_ros.nodes.entry.recognizer`: cheap checks first)."""
    from skobj_ros.nodes.entry import recognizer
    return recognizer(args)


if __name__ == '__main__':
    sys.exit(main())
