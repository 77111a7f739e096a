"""The recognizer's ``debug_image``: only when asked for and subscribed; bgr8, >= 256 px."""

import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosharness import objects_msg, RELIABLE, ResultCollector, skeleton_msg, SpinThread, wait_until
from sensor_msgs.msg import Image, PointCloud2
from skobj_ros.messages.images import decode_image, PICTURE_ENCODINGS
from skobj_ros.nodes.recognizer_node import RecognizerNode

pytestmark = pytest.mark.ros


class Pictures:
    """Collect debug images (thread-safe)."""

    def __init__(self):
        self.items, self.lock = [], threading.Lock()

    def __call__(self, msg):
        with self.lock:
            self.items.append(msg)

    def count(self):
        with self.lock:
            return len(self.items)


@pytest.fixture
def cell(ros_context, small_checkpoint, request):
    made = []

    def make(**params):
        name = f'dbg_{request.node.name[5:20]}_{len(made)}'
        params = {'model_path': str(small_checkpoint), 'stride_sec': 0.2, 'window_sec': 1.0,
                  'min_frames': 5, 'qos': 'reliable', **params}
        node = RecognizerNode(context=ros_context, namespace=name,
                              parameter_overrides=[Parameter(k, value=v)
                                                   for k, v in params.items()])
        client = rclpy.create_node(f'{name}_client', namespace=name, context=ros_context)
        pub_sk = client.create_publisher(PointCloud2, 'skeletons', RELIABLE)
        pub_obj = client.create_publisher(PointCloud2, 'objects', RELIABLE)
        results = ResultCollector(client)
        spin = SpinThread(node, client)
        assert wait_until(lambda: pub_sk.get_subscription_count() == 1
                          and pub_obj.get_subscription_count() == 1 and results.matched())
        made.append((node, client, spin))
        return node, client, pub_sk, pub_obj, results
    yield make
    for node, client, spin in made:
        spin.stop()
        client.destroy_node()
        node.destroy_node()


def feed(pub_sk, pub_obj, results, windows, timeout=30.0):
    """Publish a 30 Hz stream until ``windows`` more results came (bounded)."""
    rng = np.random.default_rng(2)
    want = len(results.snapshot()) + windows
    t0 = time.time()
    i = 0
    deadline = time.monotonic() + timeout
    while len(results.snapshot()) < want and time.monotonic() < deadline:
        stamp = t0 + i / 30.0
        pub_sk.publish(skeleton_msg(stamp, rng=rng))
        pub_obj.publish(objects_msg(stamp, rng=rng))
        i += 1
        time.sleep(max(0.0, t0 + i / 30.0 - time.time()))  # pacing like a camera, not a sync
    return len(results.snapshot()) >= want


def test_debug_image_arrives_with_size_and_encoding_and_costs_nothing_when_off(cell):
    node, client, pub_sk, pub_obj, results = cell()
    pictures = Pictures()
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                     reliability=ReliabilityPolicy.RELIABLE)
    client.create_subscription(Image, 'debug_image', pictures, qos)
    # off (the default): windows go out, no picture is drawn
    assert feed(pub_sk, pub_obj, results, 3)
    assert pictures.count() == 0 and node.debug_images == 0
    # on at runtime, with a subscriber: one picture per window
    assert node.set_parameters([Parameter('debug_image', value=True)])[0].successful
    assert feed(pub_sk, pub_obj, results, 3)
    assert wait_until(lambda: pictures.count() >= 2)
    msg = pictures.items[-1]
    assert msg.encoding == 'bgr8' and msg.width >= 256 and msg.step == 3 * msg.width
    img = decode_image(msg, PICTURE_ENCODINGS)
    assert img.shape == (msg.height, msg.width, 3) and img.any()
    stamps = {round(r['stamp'], 6) for r in results.snapshot()}
    assert round(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, 6) in stamps


def test_no_picture_is_drawn_without_a_subscriber(cell):
    node, client, pub_sk, pub_obj, results = cell(debug_image=True)
    assert feed(pub_sk, pub_obj, results, 3)
    assert node.debug_images == 0
