"""
The online benchmark's camera: skeletons and objects at a fixed rate, from its own process.

A separate process, so publishing never competes with the recognizer for
the GIL. It waits until both topics are matched, publishes ``--seconds`` of
the benchmark scene (paced by absolute deadlines, so a late frame does not
shift the rest), and prints one JSON line: messages sent and pacing.
With ``--cameras top,front,side`` it is several cameras at once: each
publishes ``<cam>/skeletons`` and ``<cam>/objects`` (its own seed of the
scene) with the same stamps, frame for frame.
"""

import argparse
import json
import sys
import time


def main(argv=None):
    """Publish the scene; exit 1 if no recognizer subscribes within ``--ready-timeout``."""
    parser = argparse.ArgumentParser(prog='python -m skobj_ros.tools.bench_publisher')
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--rate', type=float, default=30.0)
    parser.add_argument('--persons', type=int, default=2)
    parser.add_argument('--per-class', type=int, default=10)
    parser.add_argument('--namespace', default='')
    parser.add_argument('--ready-timeout', type=float, default=30.0)
    parser.add_argument('--cameras', default='',
                        help='comma list of camera namespaces (default: one, plain topics)')
    args = parser.parse_args(argv)
    cameras = [c for c in args.cameras.split(',') if c] or ['']

    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2
    from skobj_ros.bench.scene import Scene
    from skobj_ros.messages.clouds import objects_to_cloud, skeletons_to_cloud
    from skobj_ros.messages.topics import camera_topics

    rclpy.init()
    node = rclpy.create_node('bench_publisher', namespace=args.namespace or None)
    # A reliable writer matches best-effort (sensor_data) readers too.
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE)
    pubs = [(node.create_publisher(PointCloud2, camera_topics(cam).skeletons, qos),
             node.create_publisher(PointCloud2, camera_topics(cam).objects, qos),
             Scene(seed=i, persons=args.persons, per_class=args.per_class))
            for i, cam in enumerate(cameras)]
    deadline = time.monotonic() + args.ready_timeout
    while any(a.get_subscription_count() < 1 or b.get_subscription_count() < 1
              for a, b, _ in pubs):
        if time.monotonic() > deadline:
            print(json.dumps({'error': 'no subscriber matched'}))
            node.destroy_node()
            rclpy.try_shutdown()
            return 1
        time.sleep(0.01)
    n = int(round(args.seconds * args.rate))
    late = []
    t0 = time.monotonic()
    for i in range(n):
        target = t0 + i / args.rate
        wait = target - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        late.append(time.monotonic() - target)
        stamp = time.time()
        for pub_sk, pub_obj, scene in pubs:
            kp, ks, xy, os_, oc = scene.frame(i / args.rate)
            pub_sk.publish(skeletons_to_cloud(kp, ks, stamp))
            pub_obj.publish(objects_to_cloud(xy, os_, oc, stamp))
    elapsed = time.monotonic() - t0
    time.sleep(0.5)  # let the reliable writer hand its last samples over before it goes
    node.destroy_node()
    rclpy.try_shutdown()
    late_ms = 1e3 * max(late) if late else 0.0
    print(json.dumps({'skeletons': n * len(pubs), 'objects': n * len(pubs), 'seconds': elapsed,
                      'max_late_ms': late_ms}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
