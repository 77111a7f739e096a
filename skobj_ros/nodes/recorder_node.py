"""
``python -m skobj_ros record --out BAG --topics ...``: write the given topics into a bag.

Each topic is subscribed as soon as a publisher appears, with that
publisher's type and a QoS every publisher on it can serve; messages are
taken as the serialized CDR bytes DDS delivered (rclpy's ``raw=True``, the
bytes ``serialize_message`` would give) and logged at the node clock's
receive time, as ``ros2 bag record`` does.  The publishers' offered QoS
profiles go into the metadata, so a replay offers the same.

Ctrl-C and SIGTERM only set a flag: the loop then takes whatever DDS already
delivered, closes the bag (index and ``metadata.yaml``) and exits 0, so
nothing received is lost and the bag opens afterwards.  A recorder that
cannot close (``kill -9``, power loss) leaves what it had synced: the bag is
written in chunks of ``--chunk-sec`` (:data:`~skobj_ros.bags.bagio.CHUNK_SEC`),
each synced to disk, and the bag readers recover every complete chunk.

A wanted topic nobody publishes after :data:`NO_PUBLISHER_WARN_SEC` gets one
WARN at once naming the nearest topics that have publishers (a typo, another
namespace); the recorder keeps waiting for it.
"""

import signal
import sys
import threading
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from skobj_ros.bags.bagio import BagError, BagWriter, CHUNK_SEC, jazzy_typestore, normalize_type
from skobj_ros.bags.playback import message_class
from skobj_ros.messages.qos import QosSpec, rclpy_profile, spec_of
from skobj_ros.messages.topics import nearest_topics

#: Seconds between looks at the ROS graph for topics not subscribed yet.
DISCOVERY_PERIOD_SEC = 0.1
#: A wanted topic without a publisher this long after the start is warned about, once.
NO_PUBLISHER_WARN_SEC = 2.0


def subscription_qos(offered):
    """Return a subscription QoS that matches every offered profile (deep, to absorb bursts)."""
    reliable = bool(offered) and all(q.reliability == 'reliable' for q in offered)
    latched = bool(offered) and all(q.durability == 'transient_local' for q in offered)
    return rclpy_profile(QosSpec(reliability='reliable' if reliable else 'best_effort',
                                 durability='transient_local' if latched else 'volatile',
                                 history='keep_last', depth=1000))


class RecorderNode(Node):
    """Subscribes to the wanted topics once they have publishers; writes what arrives."""

    def __init__(self, writer, topics, **kwargs):
        super().__init__('recorder', **kwargs)
        self.writer = writer
        self.wanted = ['/' + t.lstrip('/') for t in topics]
        self.subscriptions_by_topic = {}
        self.skipped = {}
        self.received = 0
        self.started = time.monotonic()
        self.warned_missing = False
        self.discover()
        self.discovery_timer = self.create_timer(DISCOVERY_PERIOD_SEC, self.discover)

    def discover(self):
        """Subscribe to every wanted topic that has a publisher now."""
        types = dict(self.get_topic_names_and_types())
        for topic in self.wanted:
            if topic in self.subscriptions_by_topic or topic in self.skipped \
                    or topic not in types:
                continue
            typename = normalize_type(types[topic][0])
            if len(types[topic]) > 1:
                self.get_logger().warning(f'{topic} has several types {types[topic]}; '
                                          f'recording {typename}')
            if typename not in jazzy_typestore().fielddefs:
                self.skipped[topic] = f'{typename} is not a ROS 2 Jazzy type'
                self.get_logger().error(f'not recording {topic}: {self.skipped[topic]}')
                continue
            offered = [spec_of(info.qos_profile)
                       for info in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue  # the publisher left again
            self.writer.add_topic(topic, typename, offered)
            self.subscriptions_by_topic[topic] = self.create_subscription(
                message_class(typename), topic, self._callback(topic),
                subscription_qos(offered), raw=True)
            self.get_logger().info(f'recording {topic} ({typename})')
        if not self.warned_missing and time.monotonic() - self.started >= NO_PUBLISHER_WARN_SEC:
            self.warned_missing = True
            self.warn_missing()

    def warn_missing(self):
        """Warn once per wanted topic without a publisher, naming the nearest that have one."""
        published = [t for t in sorted(dict(self.get_topic_names_and_types()))
                     if self.count_publishers(t)]
        for topic in self.wanted:
            if topic in self.subscriptions_by_topic or topic in self.skipped:
                continue
            near = nearest_topics([topic], published)
            hint = (f'nearest topics with a publisher: {", ".join(near)}' if near else
                    f'topics with a publisher: {", ".join(published[:8]) or "none"}')
            self.get_logger().warning(f'no publisher on {topic} after '
                                      f'{NO_PUBLISHER_WARN_SEC:g} s ({hint}); still waiting '
                                      'for one')

    def _callback(self, topic):
        def on_message(raw):
            self.writer.write(topic, self.get_clock().now().nanoseconds, raw)
            self.received += 1
        return on_message


def build_parser():
    """Return the argparse parser of ``python -m skobj_ros record``."""
    from skobj_ros.cli import aliased_argument, command_parser
    parser = command_parser(
        'record',
        description='Record topics into a rosbag2 bag (or one .mcap file); Ctrl-C/SIGTERM '
                    'close it cleanly.')
    aliased_argument(parser, 'bag', text='output: a new folder, or a file ending in .mcap')
    parser.add_argument('--topics', nargs='+', required=True, help='topics to record')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    parser.add_argument('--duration', type=float, default=0.0,
                        help='stop after S seconds (default: until Ctrl-C / SIGTERM)')
    parser.add_argument('--chunk-sec', type=float, default=CHUNK_SEC, metavar='S',
                        help='write and sync the recording to disk every S seconds: what a '
                             'kill -9 or a power loss can cost at most')
    return parser


def _drain(executor, node, idle_rounds=3, limit_sec=2.0):
    """Take what DDS already delivered: spin until a few rounds bring nothing new."""
    deadline = time.monotonic() + limit_sec
    quiet, count = 0, node.received
    while quiet < idle_rounds and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
        quiet = quiet + 1 if node.received == count else 0
        count = node.received


def main(argv=None):
    """Run ``python -m skobj_ros record``; exit 2 with one line if the bag cannot be made."""
    parser = build_parser()
    from skobj_ros.cli import positional_alias
    args = parser.parse_args(argv)
    args.bag = positional_alias(parser, args, 'bag')
    if not args.chunk_sec > 0:
        parser.error(f'--chunk-sec {args.chunk_sec:g}: must be > 0 seconds')
    try:
        writer = BagWriter(args.bag, storage=args.storage, chunk_sec=args.chunk_sec)
    except BagError as exc:
        print(f'record: {exc}', file=sys.stderr)
        return 2
    stop = threading.Event()
    rclpy.init(args=[sys.argv[0]], signal_handler_options=SignalHandlerOptions.NO)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    node = RecorderNode(writer, args.topics)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + args.duration if args.duration > 0 else float('inf')
    try:
        while not stop.is_set() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            writer.sync_due()
        _drain(executor, node)
    finally:
        writer.close()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    counts = ', '.join(f'{t} {n}' for t, n in writer.counts.items()) or 'nothing'
    print(f'record: wrote {args.bag}: {counts}', file=sys.stderr)
    missing = [t for t in node.wanted if t not in node.subscriptions_by_topic]
    if missing:
        print(f'record: never saw a publisher on {", ".join(missing)}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
