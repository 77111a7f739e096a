"""The mask_centers node on real rclpy: in-process publishers, fuzzed images, large images."""

import os
from pathlib import Path
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from hypothesis import given, HealthCheck, Phase, settings, strategies as st
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosharness import RELIABLE, SpinThread, wait_until
from sensor_msgs.msg import Image, PointCloud2
from skobj_ros.core.masks import find_instances, MaskSettings
from skobj_ros.messages.clouds import objects_from_cloud
from skobj_ros.messages.images import image_msg
from skobj_ros.nodes.mask_centers_node import MaskCentersNode

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
PROFILE = ROOT / 'config' / 'fastdds_large_data.xml'


class Cloud:
    """Collect what arrives on one topic (thread-safe), with an event per message."""

    def __init__(self):
        self.items = []
        self.lock = threading.Lock()

    def __call__(self, msg):
        with self.lock:
            self.items.append(msg)

    def __len__(self):
        with self.lock:
            return len(self.items)

    def last(self):
        with self.lock:
            return self.items[-1]


class Cell:
    """A mask_centers node and a client that publishes masks and collects object clouds."""

    def __init__(self, context, name, **params):
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.node = MaskCentersNode(context=context, namespace=name,
                                    parameter_overrides=overrides)
        self.client = rclpy.create_node(f'{name}_client', namespace=name, context=context)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.pub_masks = self.client.create_publisher(Image, 'masks', qos)
        self.pub_scores = None
        self.objects = Cloud()
        self.diagnostics = Cloud()
        self.sub = self.client.create_subscription(PointCloud2, 'objects', self.objects,
                                                   RELIABLE)
        self.sub_diag = self.client.create_subscription(DiagnosticArray, '/diagnostics',
                                                        self._on_diag, RELIABLE)
        self.prefix = self.node.get_fully_qualified_name().lstrip('/')
        self.spin = SpinThread(self.node, self.client)
        assert wait_until(lambda: self.pub_masks.get_subscription_count() == 1
                          and self.sub.get_publisher_count() == 1)

    def _on_diag(self, msg):
        if any(s.name.startswith(self.prefix + ':') for s in msg.status):
            self.diagnostics(msg)

    def scores_publisher(self):
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.pub_scores = self.client.create_publisher(Image, 'mask_scores', qos)
        assert wait_until(lambda: self.pub_scores.get_subscription_count() == 1
                          and self.node.sub_scores.get_publisher_count() == 1)
        return self.pub_scores

    def publish(self, msg, count=1):
        """Publish and wait until ``count`` more clouds arrived; return the last one."""
        before = len(self.objects)
        self.pub_masks.publish(msg)
        assert wait_until(lambda: len(self.objects) >= before + count, timeout=10)
        return self.objects.last()

    def close(self):
        self.spin.stop()
        self.client.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def cell(ros_context, request):
    made = []

    def make(**params):
        made.append(Cell(ros_context, f'mc_{request.node.name[5:25]}_{len(made)}', **params))
        return made[-1]
    yield make
    for c in made:
        c.close()


def scene(h=480, w=640, two_channel=False):
    """Return a drawn mask with three parts (two touching legs), and its expected instances."""
    px = np.zeros((h, w, 2) if two_channel else (h, w), np.uint8)
    fill = (lambda v, k: (v, k)) if two_channel else (lambda v, k: v)
    px[100:140, 100:300] = fill(1, 1)  # table top
    px[200:300, 50:70] = fill(2, 1)  # leg
    px[200:300, 70:90] = fill(2, 2)  # a second leg touching the first
    px[300:400, 400:450] = fill(5, 1)  # front panel
    return px


def test_centers_are_published_in_the_topic_contract(cell):
    c = cell(output_width=1280, output_height=960)
    for two in (False, True):
        px = scene(two_channel=two)
        msg = image_msg(px, '8UC2' if two else 'mono8', 1234.5, frame_id='cam_left')
        cloud = c.publish(msg)
        assert cloud.header.frame_id == 'cam_left'
        assert (cloud.header.stamp.sec, cloud.header.stamp.nanosec) == (1234, 500_000_000)
        objs = objects_from_cloud(cloud, image_size=(1280, 960))
        expect = find_instances(px, MaskSettings(output_size=(1280, 960)))
        assert len(objs.xy) == (4 if two else 3) == len(expect)
        assert np.allclose(objs.xy, expect.xy, atol=1e-3)
        assert objs.class_ids.tolist() == expect.class_ids.tolist()
        assert np.allclose(objs.scores, 1.0)
    # nothing found: an empty cloud, still in the contract
    empty = c.publish(image_msg(np.zeros((48, 64), np.uint16), '16UC1', 5.0))
    assert empty.width == 0 and len(objects_from_cloud(empty).xy) == 0


def test_score_image_pairs_by_stamp_in_either_order(cell):
    c = cell()
    pub_scores = c.scores_publisher()
    px = scene()
    sc = np.where(px == 1, 0.8, np.where(px > 0, 0.4, 0.0)).astype(np.float32)
    pub_scores.publish(image_msg(sc, '32FC1', 10.0))  # scores first ...
    cloud = c.publish(image_msg(px, 'mono8', 10.0))
    objs = objects_from_cloud(cloud)
    assert np.allclose(sorted(objs.scores), [0.4, 0.4, 0.8], atol=1e-5)
    before = len(c.objects)  # ... then the mask first: it waits for its scores
    c.pub_masks.publish(image_msg(px, 'mono8', 11.0))
    time.sleep(0.05)  # not synchronization: gives a wrong implementation the chance to publish
    assert len(c.objects) == before
    pub_scores.publish(image_msg(sc * 0.5, '32FC1', 11.0))
    assert wait_until(lambda: len(c.objects) == before + 1)
    assert np.allclose(sorted(objects_from_cloud(c.objects.last()).scores), [0.2, 0.2, 0.4],
                       atol=1e-5)
    # no score image for this stamp: out with default_score after score_timeout_sec
    c.node.set_parameters([Parameter('default_score', value=0.3)])
    cloud = c.publish(image_msg(px, 'mono8', 12.0))
    assert np.allclose(objects_from_cloud(cloud).scores, 0.3)
    assert c.node.pairer.unpaired['no_scores'] == 1


def test_bad_images_are_dropped_counted_and_reported(cell):
    c = cell(diagnostics_period_sec=0.1)
    good = image_msg(scene(), 'mono8', 20.0)
    bad = image_msg(scene(), 'mono8', 21.0)
    bad.data = bytes(bad.data)[:-5]
    weird = image_msg(scene(), 'mono8', 22.0)
    weird.encoding = 'rgb8'
    c.pub_masks.publish(bad)  # one at a time: the input queue is 2 deep
    assert wait_until(lambda: c.node.rejected[('masks', 'truncated')] == 1)
    c.pub_masks.publish(weird)
    assert wait_until(lambda: c.node.rejected[('masks', 'encoding')] == 1)
    c.publish(good)
    assert len(c.objects) == 1

    def reported():
        if not len(c.diagnostics):
            return False
        values = {kv.key: kv.value for s in c.diagnostics.last().status for kv in s.values}
        return (values.get('rejected/masks/truncated') == '1'
                and values.get('rejected/masks/encoding') == '1')
    assert wait_until(reported)
    names = {s.name for s in c.diagnostics.last().status}
    assert names == {f'{c.prefix}: inputs', f'{c.prefix}: objects', f'{c.prefix}: parameters'}


def test_runtime_parameters(cell):
    c = cell()
    px = scene()
    assert len(objects_from_cloud(c.publish(image_msg(px, 'mono8', 30.0))).xy) == 3
    ok = c.node.set_parameters([Parameter('keep_classes', value=['leg']),
                                Parameter('min_area', value=2500)])
    assert all(r.successful for r in ok)
    objs = objects_from_cloud(c.publish(image_msg(px, 'mono8', 31.0)))
    assert objs.class_ids.tolist() == [1]  # the merged legs: 4000 px; nothing else kept
    bad = c.node.set_parameters([Parameter('keep_classes', value=['chair'])])
    assert not bad[0].successful and 'chair' in bad[0].reason
    bad = c.node.set_parameters([Parameter('min_area', value=-1)])
    assert not bad[0].successful


def test_full_hd_16uc2_mask_reaches_a_reliable_subscription(cell):
    c = cell()
    px = np.zeros((1080, 1920, 2), np.uint16)
    px[500:700, 900:1100] = (4, 1000)
    cloud = c.publish(image_msg(px, '16UC2', 40.0))
    objs = objects_from_cloud(cloud)
    assert objs.class_ids.tolist() == [3] and np.allclose(objs.xy, [[999.5, 599.5]])


# -- fuzz ---------------------------------------------------------------------------------------
ENCODINGS = ('mono8', '8UC1', 'mono16', '16UC1', '8UC2', '16UC2')
DEFECTS = {'encoding': 'encoding', 'zero': 'size', 'step': 'step', 'truncated': 'truncated',
           'longer': 'layout', 'stamp': 'stamp'}


@pytest.fixture(scope='module')
def fuzz_node(ros_context):
    node = MaskCentersNode(context=ros_context, namespace='mc_fuzz',
                           parameter_overrides=[Parameter('min_area', value=1)])
    yield node
    node.destroy_node()


@settings(max_examples=300, deadline=None, derandomize=True, database=None,
          phases=(Phase.explicit, Phase.generate), suppress_health_check=list(HealthCheck))
@given(kind=st.sampled_from(('good', 'bad', 'chaos')), encoding=st.sampled_from(ENCODINGS),
       defect=st.sampled_from(tuple(DEFECTS)), big=st.booleans(), pad=st.integers(0, 5),
       seed=st.integers(0, 2 ** 32 - 1))
def test_fuzzed_masks_never_crash_and_are_counted(fuzz_node, kind, encoding, defect, big, pad,
                                                  seed):
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(1, 40)), int(rng.integers(1, 40))
    channels = 2 if encoding.endswith('C2') else 1
    dtype = np.uint16 if '16' in encoding else np.uint8
    px = rng.integers(0, 12, (h, w, channels) if channels == 2 else (h, w)).astype(dtype)
    msg = image_msg(px, encoding, float(rng.integers(0, 10 ** 6)))
    if big or pad:  # rewrite the buffer: big-endian and/or padded rows
        rows = px.astype(px.dtype.newbyteorder('>' if big else '<')).reshape(h, -1).view(
            np.uint8)
        rows = np.concatenate([rows, rng.integers(0, 256, (h, pad)).astype(np.uint8)], 1)
        msg.data, msg.step, msg.is_bigendian = rows.tobytes(), rows.shape[1], big
    expect = None
    if kind == 'bad':
        expect = DEFECTS[defect]
        if defect == 'encoding':
            msg.encoding = str(rng.choice(['rgb8', 'bgr8', '32FC1', '', 'MONO8', '8UC3']))
        elif defect == 'zero':
            msg.width = 0
        elif defect == 'step':
            msg.step = max(0, w * channels * np.dtype(dtype).itemsize - 1)
        elif defect == 'truncated':
            msg.data = bytes(msg.data)[:-1]
        elif defect == 'longer':
            msg.data = bytes(msg.data) + b'\x01'
        elif defect == 'stamp':
            msg.header.stamp.nanosec = 1_000_000_000
    elif kind == 'chaos':  # random field values: must be accepted or rejected, never raise
        msg.height = int(rng.integers(0, 50))
        msg.width = int(rng.integers(0, 50))
        msg.step = int(rng.integers(0, 200))
        msg.encoding = str(rng.choice(ENCODINGS + ('bgr8', '')))
    before_ok = fuzz_node.published
    before_bad = sum(fuzz_node.rejected.values())
    fuzz_node.on_mask(msg)  # the code path DDS delivery ends in
    assert fuzz_node.rejected.get(('masks', 'internal'), 0) == 0
    ok = fuzz_node.published - before_ok
    bad = sum(fuzz_node.rejected.values()) - before_bad
    assert ok + bad == 1
    if kind == 'good':
        assert ok == 1
    elif kind == 'bad':
        assert bad == 1 and fuzz_node.rejected[('masks', expect)] >= 1


# -- large images between processes: reliable vs best effort ------------------------------------
PUBLISHER = r"""
import sys, time
import numpy as np
import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from skobj_ros.messages.images import image_msg
n, reliable = int(sys.argv[1]), sys.argv[2] == 'reliable'
rclpy.init(args=sys.argv)
node = rclpy.create_node('big_mask_publisher')
pub = node.create_publisher(Image, 'masks', QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=2,
    reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT))
px = np.zeros((1080, 1920, 2), np.uint16)
px[100:900, 100:1800] = (3, 7)
deadline = time.monotonic() + 60
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(1.0)  # discovery of the reverse direction (best effort has no handshake)
for i in range(n):
    pub.publish(image_msg(px, '16UC2', 100.0 + i))
    time.sleep(0.2)
time.sleep(1.0)
node.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.parametrize('qos', ['reliable', 'sensor_data'])
def test_full_hd_masks_between_processes(ros_context, qos, tmp_path):
    """Reliable with Fast DDS defaults; best effort with the shipped large-data profile."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    if qos == 'sensor_data':
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(PROFILE)
    ns = f'mc_big_{qos}'
    node = subprocess.Popen(
        [sys.executable, '-m', 'skobj_ros', 'mask_centers', '--ros-args', '-r', f'__ns:=/{ns}',
         '-p', f'qos:={qos}'], cwd=str(ROOT), env=env, stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    client = rclpy.create_node(f'{ns}_client', namespace=ns, context=ros_context)
    got = Cloud()
    sub = client.create_subscription(PointCloud2, 'objects', got, RELIABLE)
    spin = SpinThread(client)
    pub = None
    try:
        assert wait_until(lambda: sub.get_publisher_count() == 1, timeout=60)
        n = 8
        pub = subprocess.run([sys.executable, '-c', PUBLISHER, str(n),
                              'reliable' if qos == 'reliable' else 'best_effort',
                              '--ros-args', '-r', f'__ns:=/{ns}'],
                             env=env, cwd=str(tmp_path),
                             capture_output=True, text=True, timeout=120)
        assert pub.returncode == 0, pub.stderr[-2000:]
        wait_until(lambda: len(got) >= n, timeout=10)
        received = len(got)
        if qos == 'reliable':
            assert received == n
        else:  # best effort may drop under load, but not most of them (defaults: 4 of 30)
            assert received >= n - 2, f'{received} of {n} masks arrived best effort'
        objs = objects_from_cloud(got.last())
        assert objs.class_ids.tolist() == [2] and np.allclose(objs.xy, [[949.5, 499.5]])
    finally:
        spin.stop()
        client.destroy_node()
        node.send_signal(2)
        try:
            node.wait(10)
        except subprocess.TimeoutExpired:
            node.kill()
            node.wait()


def test_config_file_lists_every_parameter_with_its_default():
    import yaml
    from skobj_ros.nodes.mask_centers_node import PARAMS
    values = yaml.safe_load((ROOT / 'config' / 'mask_centers.yaml').read_text())
    values = values['mask_centers']['ros__parameters']
    assert set(values) == {p.name for p in PARAMS}
    for p in PARAMS:
        assert values[p.name] == p.default, p.name


def test_ros2_run_executable_name_maps_to_the_command(monkeypatch, capsys):
    from skobj_ros.__main__ import COMMANDS, ros2_name, run_tool
    assert ros2_name('mask-centers') == 'mask_centers' and 'mask-centers' in COMMANDS
    monkeypatch.setattr(sys, 'argv', ['/opt/ws/install/skobj_ros/lib/skobj_ros/mask_centers',
                                      '--help'])
    assert run_tool() == 0
    assert 'usage: ros2 run skobj_ros mask_centers' in capsys.readouterr().out
