"""
The ``mask_centers`` node: a segmenter's masks in, the recognizer's object clouds out.

``masks`` (sensor_msgs/Image: a class map or a class + instance map) and
the optional ``mask_scores`` (32FC1) become ``objects`` (PointCloud2, the
topic contract of :mod:`skobj_ros.messages.clouds`), one point per instance at its
center of mass.  The work is :mod:`skobj_ros.core.masks`; this module wires
topics, parameters and ``/diagnostics`` to it.  See README, "Objects from
masks" for the contract, the parameters and what QoS large images need.
"""

from collections import Counter
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, PointCloud2
from skobj_ros.core.diagnostics import CentersDiagnostics, CentersState, parameters_status
from skobj_ros.core.masks import find_instances, MaskPeriod, MaskSettings, pair_key, ScorePairer
from skobj_ros.core.params import MASK_CENTERS_PARAMS, MASK_CENTERS_PARAMS_BY_NAME
from skobj_ros.layout import IKEA_OBJECT_CLASSES
from skobj_ros.messages import topics
from skobj_ros.messages.clouds import objects_to_cloud
from skobj_ros.messages.errors import ImageError
from skobj_ros.messages.images import decode_image, decode_scores, image_stamp
from skobj_ros.messages.qos import input_profile
from skobj_ros.nodes.diagnostics_msg import to_diagnostic_array
from skobj_ros.nodes.params import check_changes, declare_all, read_all
from skobj_ros.nodes.runner import reject_input, watch_name

PARAMS, PARAMS_BY_NAME = MASK_CENTERS_PARAMS, MASK_CENTERS_PARAMS_BY_NAME


class MaskCentersNode(Node):
    """Masks -> object centers for one camera: see README, "Objects from masks"."""

    def __init__(self, **kwargs):
        super().__init__('mask_centers', **kwargs)
        self.steady = time.monotonic
        try:
            p = declare_all(self, PARAMS)
        except ValueError:
            self.destroy_node()
            raise
        self.classes = tuple(p['object_classes']) or IKEA_OBJECT_CLASSES
        self.settings = self._settings(p)
        self.lock = threading.Lock()
        self.received, self.rejected, self.dropped = Counter(), Counter(), Counter()
        self.published = self.instances = 0
        self.mask_period = MaskPeriod()
        self.pairer = ScorePairer(p['score_timeout_sec'])
        self.diagnostics = CentersDiagnostics(self.get_fully_qualified_name().lstrip('/'),
                                              now=self.steady())

        qos_in = input_profile(p['qos'], p['qos_depth'])
        self.sub_masks = self.create_subscription(Image, topics.MASKS, self.on_mask, qos_in)
        self.sub_scores = self.create_subscription(Image, topics.MASK_SCORES, self.on_scores,
                                                   qos_in)
        self.pub_objects = self.create_publisher(
            PointCloud2, topics.OBJECTS, QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                                    reliability=ReliabilityPolicy.RELIABLE))
        self.pub_diagnostics = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS,
            QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE))
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.after_set_parameters)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.expire_timer = self.create_timer(0.05, self.on_expire, clock=steady)
        self.diagnostics_timer = self.create_timer(p['diagnostics_period_sec'],
                                                   self.publish_diagnostics, clock=steady)
        self.name_timer = watch_name(self, 'mask_centers')
        self.get_logger().info(
            f'mask centers: {len(self.classes)} classes, qos {p["qos"]} depth {p["qos_depth"]}, '
            f'min_area {self.settings.min_area}, output size {self.settings.output_size}')

    def _settings(self, p):
        """Return the MaskSettings for parameter values ``p``; ValueError for unknown names."""
        unknown = [n for n in p['keep_classes'] if n not in self.classes]
        if unknown:
            raise ValueError(f'keep_classes: {unknown} not in object_classes {self.classes}')
        return MaskSettings(
            num_classes=len(self.classes),
            keep_classes=tuple(self.classes.index(n) for n in p['keep_classes']),
            min_area=p['min_area'], default_score=p['default_score'],
            output_size=(p['output_width'], p['output_height']), max_objects=p['max_objects'])

    # -- input callbacks -----------------------------------------------------------------------
    def on_mask(self, msg):
        """Decode one mask and publish its centers (or hold it for its scores); never raises."""
        try:
            image_stamp(msg, 'masks')
            pixels = decode_image(msg)
            now = self.steady()
            with self.lock:
                self.received['masks'] += 1
                self.mask_period.add(now)
            wait = self.sub_scores.get_publisher_count() > 0
            ready = self.pairer.add_mask(pair_key(msg), (msg, pixels), now, wait=wait)
        except ImageError as exc:
            self._reject('masks', exc)
            return
        except Exception as exc:  # noqa: BLE001 - a callback must never raise
            self._reject('masks', exc, reason='internal')
            return
        self._publish(ready)

    def on_scores(self, msg):
        """Decode one score image and pair it with its mask; never raises."""
        try:
            image_stamp(msg, 'mask_scores')
            scores = decode_scores(msg)
            with self.lock:
                self.received['mask_scores'] += 1
            ready = self.pairer.add_scores(pair_key(msg), scores, self.steady())
        except ImageError as exc:
            self._reject('mask_scores', exc)
            return
        except Exception as exc:  # noqa: BLE001 - a callback must never raise
            self._reject('mask_scores', exc, reason='internal')
            return
        self._publish(ready)

    def on_expire(self):
        """Send the masks whose score image did not come in time with the default score."""
        try:
            self._publish(self.pairer.expire(self.steady()))
        except Exception as exc:  # noqa: BLE001 - a timer must never raise
            self.get_logger().error(f'score pairing failed: {exc!r}', throttle_duration_sec=5.0)

    def _publish(self, ready):
        for (msg, pixels), scores in ready:
            try:
                t0 = time.perf_counter()
                try:
                    found = find_instances(pixels, self.settings, scores)
                except ImageError as exc:  # a score image that does not fit its mask
                    self._reject('mask_scores', exc)
                    found = find_instances(pixels, self.settings, None)
                cloud = objects_to_cloud(found.xy, found.scores, found.class_ids,
                                         msg.header.stamp, msg.header.frame_id)
                self.pub_objects.publish(cloud)
                self.diagnostics.processing.add(1e3 * (time.perf_counter() - t0))
                with self.lock:
                    self.published += 1
                    self.instances += len(found)
                    self.dropped.update(found.dropped)
            except Exception as exc:  # noqa: BLE001 - keep going after one bad mask
                self._reject('masks', exc, reason='internal')

    def _reject(self, topic, exc, reason=None):
        reject_input(self, topic, exc, reason)

    # -- diagnostics -----------------------------------------------------------------------------
    def node_state(self):
        """Return a consistent copy of the counters for the health report."""
        with self.lock:
            return CentersState(
                received=dict(self.received), rejected=dict(self.rejected),
                published=self.published, instances=self.instances, dropped=dict(self.dropped),
                unpaired=dict(self.pairer.unpaired),
                mask_age=self.mask_period.age(self.steady()),
                budget_ms=self.mask_period.budget_ms())

    def publish_diagnostics(self):
        """Publish the health report on /diagnostics; never raises."""
        try:
            statuses = self.diagnostics.report(self.steady(), self.node_state())
            statuses.append(parameters_status(self.diagnostics.prefix, self.unknown_parameters))
            self.pub_diagnostics.publish(to_diagnostic_array(
                statuses, self.get_clock().now().to_msg(), self.get_fully_qualified_name()))
        except Exception as exc:  # noqa: BLE001 - a timer must never raise
            self.get_logger().error(f'diagnostics failed: {exc!r}', throttle_duration_sec=5.0)

    # -- parameters ------------------------------------------------------------------------------
    def on_set_parameters(self, params):
        """Validate runtime changes; a rejected change leaves the old values in force."""
        return check_changes(params, self._check_together, True, PARAMS_BY_NAME, lifecycle=False)

    def _check_together(self, params):
        """Raise ValueError when ``params`` with the values in force make no settings."""
        values = read_all(self, PARAMS)
        values.update({p.name: p.value for p in params if p.name in values})
        self._settings(values)

    def after_set_parameters(self, params):
        """Apply accepted changes."""
        self.settings = self._settings(read_all(self, PARAMS))
        self.pairer.timeout_sec = float(self.get_parameter('score_timeout_sec').value)


def main(args=None):
    """Run the node (:func:`skobj_ros.nodes.entry.mask_centers`: cheap checks first)."""
    from skobj_ros.nodes.entry import mask_centers
    return mask_centers(args)


if __name__ == '__main__':
    sys.exit(main())
