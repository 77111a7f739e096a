"""The recognizer with several cameras: per-camera topics, one batch per tick, fused output."""

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from rosharness import objects_msg, RELIABLE, ResultCollector, skeleton_msg, SpinThread, wait_until
from sensor_msgs.msg import PointCloud2
from skobj_ros.core.scheduler import SIM_INPUT_WAIT
from skobj_ros.nodes.recognizer_node import RecognizerNode, StartupError
from std_msgs.msg import String

pytestmark = pytest.mark.ros

SIM = {'stride_sec': 0.5, 'window_sec': 1.0, 'min_frames': 5, 'min_window_fill': 0.0,
       'qos': 'reliable', 'use_sim_time': True, 'max_stamp_ahead_sec': 0.0,
       'object_timeout_sec': 3600.0, 'backend': 'fp32'}


class FusedCollector(ResultCollector):
    """The fused outputs: ``action_result_fused`` and ``action_fused``."""

    def __init__(self, node, prefix):
        super().__init__(node, prefix)
        for sub in self._subs:
            node.destroy_subscription(sub)
        self._subs = [
            node.create_subscription(String, prefix + 'action_result_fused', self._on_result,
                                     RELIABLE),
            node.create_subscription(String, prefix + 'action_fused', self._on_label, RELIABLE)]


def node(context, checkpoint, namespace, **params):
    overrides = [Parameter(k, value=v) for k, v in dict(SIM, model_path=str(checkpoint),
                                                        **params).items()]
    return RecognizerNode(context=context, namespace=namespace, parameter_overrides=overrides)


def test_cameras_equal_single_camera_nodes_and_fuse(ros_context, small_checkpoint):
    multi = node(ros_context, small_checkpoint, 'mc_multi', cameras=['cam_a', 'cam_b'])
    single = node(ros_context, small_checkpoint, 'mc_single')
    client = rclpy.create_node('mc_client', context=ros_context)
    pubs = {('mc_multi/cam_a', c): None for c in ('skeletons', 'objects')}
    pubs.update({('mc_multi/cam_b', c): None for c in ('skeletons', 'objects')})
    pubs.update({('mc_single', c): None for c in ('skeletons', 'objects')})
    pubs = {key: client.create_publisher(PointCloud2, f'/{key[0]}/{key[1]}', RELIABLE)
            for key in pubs}
    clock = client.create_publisher(Clock, '/clock', 10)
    results = {cam: ResultCollector(client, f'/mc_multi/{cam}/') for cam in ('cam_a', 'cam_b')}
    alone = ResultCollector(client, '/mc_single/')
    fused = FusedCollector(client, '/mc_multi/')
    spin = SpinThread(multi, single, client)
    try:
        assert multi.cams.names == ('cam_a', 'cam_b')
        assert wait_until(lambda: all(p.get_subscription_count() == 1 for p in pubs.values())
                          and all(r.matched() for r in (*results.values(), alone))
                          and fused.matched())
        # Camera b sees the person elsewhere than camera a; the single node sees camera b.
        for i in range(60):
            stamp = 1.0 + i / 30
            for ns, center, seed in (('mc_multi/cam_a', (700.0, 500.0), i),
                                     ('mc_multi/cam_b', (1100.0, 450.0), 1000 + i),
                                     ('mc_single', (1100.0, 450.0), 1000 + i)):
                rng = np.random.default_rng(seed)
                pubs[(ns, 'skeletons')].publish(skeleton_msg(stamp, center=center, rng=rng))
                pubs[(ns, 'objects')].publish(objects_msg(stamp, rng=np.random.default_rng(seed)))
        assert wait_until(lambda: multi.inputs.received['skeletons'] == 120
                          and single.inputs.received['skeletons'] == 60
                          and multi.inputs.received['objects'] == 120, timeout=30)
        # The clock passes 3.0 by SIM_INPUT_WAIT of a stride, as the frames stop before it.
        for k, t in enumerate((2.0, 2.5, 3.0 + SIM_INPUT_WAIT * SIM['stride_sec'])):
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = int(t), int(round((t % 1) * 1e9))
            clock.publish(msg)
            # ... and both inference threads done with it: a tick that finds one still busy
            # (results go out before the thread is free) is skipped by design, not queued.
            assert wait_until(lambda: len(alone.snapshot()) > k and len(fused.snapshot()) > k
                              and all(len(r.snapshot()) > k for r in results.values())
                              and multi.worker.idle() and single.worker.idle(),
                              timeout=30), k
        for got, want in zip(results['cam_b'].snapshot(), alone.snapshot()):
            assert got['stamp'] == want['stamp'] and got['frames'] == want['frames']
            assert got['camera'] == 'cam_b' and got['batch'] == 2
            assert got['label'] == want['label']
            for name, p in want['scores'].items():
                assert abs(got['scores'][name] - p) <= 1e-4
        a, b = results['cam_a'].snapshot()[0], results['cam_b'].snapshot()[0]
        assert a['scores'] != b['scores']
        f = fused.snapshot()[0]
        assert f['schema'] == 'skobj_ros/action_result_fused/1'
        assert f['cameras'] == ['cam_a', 'cam_b'] and f['stamp'] == max(a['stamp'], b['stamp'])
        for name in f['scores']:
            assert f['scores'][name] == pytest.approx((a['scores'][name] + b['scores'][name]) / 2)
        assert multi.inputs.windows == 2 * len(fused.snapshot())
        assert fused.labels == [r['label'] for r in fused.snapshot()]
    finally:
        spin.stop()
        client.destroy_node()
        multi.destroy_node()
        single.destroy_node()


def test_bad_camera_names_refuse_to_start(ros_context, small_checkpoint):
    with pytest.raises(StartupError, match='cameras'):
        node(ros_context, small_checkpoint, 'mc_bad', cameras=['cam a'])


def test_node_says_once_when_the_cpu_cannot_keep_up(ros_context, small_checkpoint):
    slow = node(ros_context, small_checkpoint, 'mc_slow', use_sim_time=False, stride_sec=0.2,
                num_threads=1)
    lines = []

    class Logger:
        def warning(self, text):
            lines.append(text)
    try:
        slow.get_logger = Logger
        for _ in range(10):  # what a too-slow CPU records
            slow.diagnostics.record_window(430.0, 450.0)
        slow.check_keep_up()
        slow.check_keep_up()
        assert len(lines) == 1, lines
        for part in ('430 ms', '200 ms', 'stride_sec', 'num_threads (now 1)'):
            assert part in lines[0]
        status = {s.name.split(': ')[1]: s
                  for s in slow.health_report()}['windows']
        assert status.level == 1 and 'cannot keep up' in status.message
        assert dict(status.values)['window_ms_p50'] == '430.000'
        assert dict(status.values)['stride_sec'] == '0.200'
    finally:
        slow.destroy_node()
