"""
``demo-source``: a scripted synthetic assembly stream published in real time.

Skeletons, objects (ready-made centers, or masks for ``mask_centers``) and
``ground_truth``, from the synthetic generator, one camera or up to three
(``--num-cameras``).  It waits for its subscribers first and says what it waits
for; ``demo`` (:mod:`skobj_ros.tools.demo`) starts it as a process.
"""

import sys
import time

#: Where the demo's objects come from: ready-made centers, or masks through mask_centers.
OBJECT_SOURCES = ('centers', 'masks')
#: Mask size / camera image size in the masks demo (quarter size: 270 x 480 maps).
MASK_SCALE = 0.25
#: Camera namespaces of ``demo --num-cameras N``: the generator's views, in this order.
CAMERA_VIEWS = ('top', 'front', 'side')


def _wait_for_subscribers(node, publishers, seconds, truth=None):
    """
    Spin until every perception publisher has a subscriber, or ``seconds`` pass; say so once.

    A recognizer never subscribes to ``ground_truth`` (``truth``), so it is
    not waited for by itself; but when the graph already shows a subscriber
    to it (the demo's scorer, a recorder), its match is waited for too:
    labels published before it matched would be lost and the first windows
    scored against no truth.
    """
    import rclpy

    def unmatched():
        missing = [p for p in publishers if p.get_subscription_count() == 0]
        if truth is not None and not missing \
                and node.count_subscribers(truth.topic_name) > truth.get_subscription_count():
            missing.append(truth)
        return missing
    deadline = time.monotonic() + seconds
    print(f'demo-source: waiting up to {seconds:g} s for a subscriber on '
          f'{", ".join(p.topic_name for p in publishers)}', file=sys.stderr, flush=True)
    while unmatched() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    missing = unmatched()
    if missing:
        print(f'demo-source: no subscriber on {", ".join(p.topic_name for p in missing)} '
              f'after {seconds:g} s; publishing anyway', file=sys.stderr, flush=True)


def main(argv=None):
    """Run ``demo-source``: publish a synthetic assembly stream in real time."""
    from skobj_ros.cli import command_parser, renamed
    parser = command_parser(
        'demo-source',
        description='Publish a scripted synthetic assembly stream (skeletons, objects, '
                    'ground_truth) in real time.')
    parser.add_argument('--actions', dest='segments', type=int, default=24,
                        help='actions in the script')
    parser.add_argument('--seconds', type=float, default=60.0, help='stop after this long')
    parser.add_argument('--seed', type=int, default=7)
    parser.add_argument('--wait', type=float, default=60.0,
                        help='wait this long for a subscriber on each perception topic '
                             '(skeletons and objects, or masks) before starting; ground_truth '
                             'only once something subscribes to it')
    parser.add_argument('--object-source', dest='objects', choices=OBJECT_SOURCES,
                        default='centers',
                        help='centers: object clouds; masks: class + instance maps and score '
                             'images for mask_centers')
    parser.add_argument('--mask-scale', type=float, default=MASK_SCALE,
                        help='mask size / camera image size (masks only)')
    parser.add_argument('--num-cameras', dest='cameras', type=int, default=0,
                        help='film the scene with this many cameras (1-3: top, front, side), '
                             'publishing <view>/skeletons and <view>/objects; 0 = one unnamed '
                             'stream')
    renamed(parser, '--segments', '--actions', 'segments', type=int)
    renamed(parser, '--objects', '--object-source', 'objects', choices=OBJECT_SOURCES)
    renamed(parser, '--cameras', '--num-cameras', 'cameras', type=int)
    args, ros_args = parser.parse_known_args(argv)
    if not 0 <= args.cameras <= len(CAMERA_VIEWS):
        parser.error(f'--num-cameras {args.cameras}: must be 0-{len(CAMERA_VIEWS)}')
    if args.cameras:
        if args.objects != 'centers':
            parser.error('--num-cameras publishes object centers (--object-source centers)')
        return _source_cameras(args, ros_args)

    import numpy as np
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2
    from skobj_ros.datasets.stream_messages import frame_messages
    from skobj_ros.datasets.synth import generate_stream
    from std_msgs.msg import String

    masks = args.objects == 'masks'
    stream = generate_stream(n_segments=args.segments, seed=args.seed, truth=masks)
    fps = float(stream['fps'])
    n = min(len(stream['stamp']), int(args.seconds * fps))
    rclpy.init(args=[sys.argv[0]] + ros_args)
    node = rclpy.create_node('demo_source')
    pub_sk = node.create_publisher(PointCloud2, 'skeletons', qos_profile_sensor_data)
    if masks:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Image
        from skobj_ros.messages.images import image_msg
        from skobj_ros.datasets.mask_render import render_masks
        # Reliable and shallow, as mask_centers subscribes (large images: README, QoS).
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2,
                         reliability=ReliabilityPolicy.RELIABLE)
        pub_mask = node.create_publisher(Image, 'masks', qos)
        pub_score = node.create_publisher(Image, 'mask_scores', qos)
        image_size = stream['img_shape'][::-1]
        px_per_m = stream['truth']['camera']['scale']
    else:
        pub_obj = node.create_publisher(PointCloud2, 'objects', qos_profile_sensor_data)
    pub_gt = node.create_publisher(String, 'ground_truth', 100)

    def publish(i, stamp):
        skeletons, objects, label = frame_messages(stream, i, stamp, present_only=False)
        pub_sk.publish(skeletons)
        if masks:
            pixels, scores = render_masks(
                stream['object_xy'][i], stream['object_score'][i], stream['object_class'][i],
                image_size, px_per_m, scale=args.mask_scale)
            pub_score.publish(image_msg(scores, '32FC1', stamp))
            pub_mask.publish(image_msg(pixels, '8UC2' if pixels.dtype == np.uint8
                                       else '16UC2', stamp))
        else:
            pub_obj.publish(objects)
        pub_gt.publish(label)
    return _publish_in_real_time(
        node, [pub_sk] + ([pub_mask] if masks else [pub_obj]), pub_gt, args.wait, n, fps,
        publish)


def _publish_in_real_time(node, publishers, truth, wait, frames, fps, publish):
    """Wait for subscribers, call ``publish(i, stamp)`` at ``fps``; shut down at the end."""
    import rclpy
    try:
        _wait_for_subscribers(node, publishers, wait, truth)
        t0 = time.time()
        for i in range(frames):
            publish(i, t0 + i / fps)
            time.sleep(max(0.0, t0 + (i + 1) / fps - time.time()))
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _source_cameras(args, ros_args):
    """Publish the stream as seen by ``--num-cameras`` cameras, frame for frame, same stamps."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2
    from skobj_ros.datasets.stream_messages import frame_messages
    from skobj_ros.datasets.synth import generate_stream
    from skobj_ros.messages.topics import camera_topics
    from std_msgs.msg import String

    views = CAMERA_VIEWS[:args.cameras]
    stream = generate_stream(n_segments=args.segments, seed=args.seed, views=views)
    cams = [(camera_topics(view), dict(stream['views'][view], classes=stream['classes'],
                                       label=stream['label'])) for view in views]
    fps = float(stream['fps'])
    n = min(len(stream['stamp']), int(args.seconds * fps))
    rclpy.init(args=[sys.argv[0]] + ros_args)
    node = rclpy.create_node('demo_source')
    pubs = [(node.create_publisher(PointCloud2, names.skeletons, qos_profile_sensor_data),
             node.create_publisher(PointCloud2, names.objects, qos_profile_sensor_data), view)
            for names, view in cams]
    pub_gt = node.create_publisher(String, 'ground_truth', 100)

    def publish(i, stamp):
        for pub_sk, pub_obj, view in pubs:  # every camera sees the same instant
            skeletons, objects, label = frame_messages(view, i, stamp, present_only=False)
            pub_sk.publish(skeletons)
            pub_obj.publish(objects)
        pub_gt.publish(label)
    return _publish_in_real_time(node, [p for cam in pubs for p in cam[:2]], pub_gt, args.wait,
                                 n, fps, publish)
