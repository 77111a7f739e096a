"""
``python -m skobj_ros replay BAG``: publish a recorded bag, optionally driving ``/clock``.

Timing lives in :func:`skobj_ros.bags.playback.play` (no ROS in it); the
node only owns publishers.
Messages go out at their original relative log times scaled by ``--rate``,
as the recorded bytes (header stamps untouched) with the QoS the bag's
publishers offered (:func:`skobj_ros.bags.bagio.playback_qos`).

With ``--clock`` the replayer publishes ``rosgraph_msgs/Clock`` at
``--clock-hz`` carrying bag log time minus a lag (``CLOCK_LAG_SEC``, 20 ms of
bag time): every message is published before the clock reaches its log time,
so a recognizer with ``use_sim_time:=true`` has the messages a tick needs
when the tick fires.  ``infer-bag`` cuts its windows with the same lag and
gets the same windows.  With ``--loop`` the bag restarts and the clock jumps
back to its start; rclpy's sim-time timer then re-arms one period after the
jump and the recognizer's window resets on the backwards stamps.
"""

import signal
import sys
import threading
import time

from builtin_interfaces.msg import Time
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from skobj_ros.bags.bagio import BagError, open_bag, playback_qos
from skobj_ros.bags.playback import message_class, play, to_rclpy
from skobj_ros.messages.qos import rclpy_profile


class ReplayerNode(Node):
    """Publishers for a bag's topics (recorded names unless remapped) and ``/clock``."""

    def __init__(self, bag, topics, remap=None, clock=False, **kwargs):
        super().__init__('replayer', **kwargs)
        remap = remap or {}
        self.bag = bag
        self.publishers_by_topic = {}
        self._convert = {}
        for topic in topics:
            info = bag.topics[topic]
            cls = message_class(info.msgtype)
            name = remap.get(topic, topic)
            self.publishers_by_topic[topic] = self.create_publisher(
                cls, name, rclpy_profile(playback_qos(info)))
            if not bag.layout_is_jazzy(topic):
                self._convert[topic] = cls
        self.clock_publisher = None
        if clock:
            self.clock_publisher = self.create_publisher(
                Clock, '/clock', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def publish(self, message):
        """Publish one bag message: its recorded bytes, or a converted message."""
        cls = self._convert.get(message.topic)
        if cls is None:
            self.publishers_by_topic[message.topic].publish(message.raw)
        else:
            self.publishers_by_topic[message.topic].publish(
                to_rclpy(self.bag.decode(message), cls))

    def publish_clock(self, ns):
        """Publish ``/clock`` = ``ns`` nanoseconds of bag time."""
        ns = max(0, int(ns))
        self.clock_publisher.publish(
            Clock(clock=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)))

    def wait_delivered(self, timeout_sec=2.0):
        """
        Wait until reliable subscribers acknowledged everything published.

        Destroying a publisher right after its last message can drop what a
        reliable reader has not acknowledged yet: the end of a replay would
        be lost to the recognizer.
        """
        deadline = Duration(seconds=timeout_sec)
        return all(pub.wait_for_all_acked(deadline) for pub in self.publishers_by_topic.values())

    def matched(self):
        """Return whether every publisher has at least one subscriber."""
        pubs = list(self.publishers_by_topic.values())
        if self.clock_publisher is not None:
            pubs.append(self.clock_publisher)
        return all(p.get_subscription_count() > 0 for p in pubs)


def parse_remaps(pairs):
    """Return ``{bag topic: published name}`` from ``from:=to`` strings."""
    out = {}
    for pair in pairs or ():
        src, sep, dst = pair.partition(':=')
        if not sep or not src or not dst:
            raise ValueError(f'--remap {pair!r}: expected FROM:=TO')
        out['/' + src.lstrip('/')] = dst
    return out


def replay_summary(bag, passes, reached_ns, interrupted):
    """
    Return the closing line: the passes made, or how far an interrupted replay got.

    ``reached_ns`` is the log time of the last message published.
    """
    if not interrupted:
        return f'replayed {bag.path} ({passes} pass{"es" if passes != 1 else ""})'
    start, end = bag.start_ns or 0, bag.end_ns or 0
    return (f'replay interrupted: {bag.path} played to {(reached_ns - start) * 1e-9:.1f} s of '
            f'{(end - start) * 1e-9:.1f} s' + (f' (pass {passes})' if passes > 1 else ''))


def build_parser():
    """Return the argparse parser of ``python -m skobj_ros replay``."""
    from skobj_ros.cli import command_parser
    parser = command_parser(
        'replay',
        description='Publish a recorded bag with its original timing (header stamps '
                    'untouched, recorded QoS); --clock drives /clock for use_sim_time nodes.')
    parser.add_argument('bag', help='rosbag2 folder, or an .mcap / .db3 file')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor')
    parser.add_argument('--loop', action='store_true', help='restart at the end (Ctrl-C ends)')
    parser.add_argument('--clock', action='store_true', help='publish /clock with bag time')
    parser.add_argument('--clock-hz', type=float, default=100.0, help='/clock rate (wall)')
    parser.add_argument('--topics', nargs='+', help='replay only these bag topics')
    parser.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                        help='publish bag topic FROM as TO (repeatable)')
    parser.add_argument('--skeletons', help='skeleton topic (checked; default: ends in '
                                            '"skeletons")')
    parser.add_argument('--objects', help='object topic (checked; default: ends in "objects")')
    parser.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='S',
                        help='wait up to S seconds until every topic has a subscriber')
    parser.add_argument('--no-progress', '--quiet', dest='quiet', action='store_true',
                        help='no progress bar (there is none either when stderr is no terminal)')
    return parser


def main(argv=None):
    """Run ``python -m skobj_ros replay``; exit 2 with one line on a bad bag or argument."""
    args = build_parser().parse_args(argv)
    stop = threading.Event()
    try:
        remap = parse_remaps(args.remap)
        if args.rate <= 0:
            raise ValueError(f'--rate must be > 0, got {args.rate}')
        bag = open_bag(args.bag)
    except (BagError, ValueError) as exc:
        print(f'replay: {exc}', file=sys.stderr)
        return 2
    with bag:
        if bag.recovered:
            print(f'replay: {bag.recovered}', file=sys.stderr)
        try:
            bag.pick_roles(args.skeletons, args.objects)
            topics = args.topics or list(bag.topics)
            topics = ['/' + t.lstrip('/') for t in topics]
            missing = [t for t in topics if t not in bag.topics]
            if missing:
                raise BagError(f'{bag.path}: no topic {missing[0]!r} in this bag '
                               f'(topics: {", ".join(bag.topics)})')
            for topic in topics:
                message_class(bag.topics[topic].msgtype)
        except BagError as exc:
            print(f'replay: {exc}', file=sys.stderr)
            return 2
        rclpy.init(args=[sys.argv[0]], signal_handler_options=SignalHandlerOptions.NO)
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda *_: stop.set())
        node = None
        try:
            node = ReplayerNode(bag, topics, remap=remap, clock=args.clock)
            deadline = time.monotonic() + args.wait_for_subscribers
            while (args.wait_for_subscribers and not node.matched()
                   and time.monotonic() < deadline and not stop.is_set()):
                stop.wait(0.02)
            from skobj_ros.progress import progress
            # One pass of messages; a loop restarts the bar's count (it shows the pass).
            bar = progress(total=sum(bag.topics[t].count for t in topics), desc='replay',
                           unit='msg', quiet=args.quiet)

            reached = [bag.start_ns]

            def publish(message):
                node.publish(message)
                reached[0] = message.log_ns
                if bar.n >= bar.total:
                    bar.reset()
                bar.update()
            try:
                passes = play(bag, publish, topics, rate=args.rate, loop=args.loop,
                              clock=node.publish_clock if args.clock else None,
                              clock_hz=args.clock_hz, stop=stop)
            finally:
                bar.close()
            node.wait_delivered()
            print(replay_summary(bag, passes, reached[0], stop.is_set()), file=sys.stderr)
        except BagError as exc:
            print(f'replay: {exc}', file=sys.stderr)
            return 2
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
