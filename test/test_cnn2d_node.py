"""The node and infer-bag with a 2D-CNN checkpoint: encoder and network come from the file."""

import math
import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosharness import (objects_msg, RELIABLE, ResultCollector, skeleton_msg, SpinThread,
                        wait_until)
from sensor_msgs.msg import PointCloud2
from skobj_ros.bags import demo_bag, infer as offline
from skobj_ros.bags.bagio import open_bag
from skobj_ros.core.recognizer import Recognizer, RecognizerConfig
from skobj_ros.networks.checkpoint import load_checkpoint, make_random_checkpoint
from skobj_ros.nodes.recognizer_node import RecognizerNode

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent
PARAMS = {'stride_sec': 0.5, 'window_sec': 1.0, 'min_frames': 5, 'min_window_fill': 0.0,
          'qos': 'reliable', 'num_threads': 1, 'warmup': False}


@pytest.fixture(scope='module')
def cnn2d_checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp('cnn2d') / 'cnn2d_small.safetensors'
    make_random_checkpoint(str(path), seed=0, class_names=[f'action {i}' for i in range(5)],
                           model_type='cnn2d', input_size=(32, 32), base_channels=4,
                           stage_blocks=(1, 1, 1, 1))
    return path


def test_recognizer_core_encodes_skeleton_images(cnn2d_checkpoint):
    from skobj_ros.backends import make_backend
    model, meta, cid = load_checkpoint(cnn2d_checkpoint)
    core = Recognizer(make_backend('auto', model), meta, cid, RecognizerConfig(min_frames=3))
    bare = {'total_frames': 4, 'img_shape': (1080, 1920)}  # no person, no object: black
    assert core.pipeline(bare)['imgs'].shape == (3, 32, 32)
    assert np.isclose(core.warmup().sum(), 1.0)
    with pytest.raises(ValueError, match='one object per class'):
        core.reconfigure(object_mode='all')
    assert core.object_mode == 'most_relevant'  # the rejected change left the old one
    with pytest.raises(ValueError, match='one object per class'):
        Recognizer(make_backend('eager', model), meta, cid, RecognizerConfig(object_mode='all'))


def test_node_publishes_cnn2d_results_from_an_in_process_publisher(ros_context,
                                                                   cnn2d_checkpoint):
    overrides = [Parameter(k, value=v) for k, v in dict(
        PARAMS, model_path=str(cnn2d_checkpoint), stride_sec=0.2,
        person_selection='all').items()]  # both persons into the image, not the worker alone
    node = RecognizerNode(context=ros_context, namespace='cnn2d_cell',
                          parameter_overrides=overrides)
    client = rclpy.create_node('cnn2d_client', namespace='cnn2d_cell', context=ros_context)
    pub_sk = client.create_publisher(PointCloud2, 'skeletons', RELIABLE)
    pub_obj = client.create_publisher(PointCloud2, 'objects', RELIABLE)
    results = ResultCollector(client)
    spin = SpinThread(node, client)
    try:
        assert wait_until(lambda: pub_sk.get_subscription_count() == 1
                          and pub_obj.get_subscription_count() == 1 and results.matched())
        rng = np.random.default_rng(1)
        t0 = time.time()
        frames = 45
        for i in range(frames):
            stamp = t0 + i / 30.0
            pub_sk.publish(skeleton_msg(stamp, persons=2, rng=rng))
            pub_obj.publish(objects_msg(stamp, rng=rng))
            time.sleep(max(0.0, t0 + (i + 1) / 30.0 - time.time()))  # pace like a camera
        assert wait_until(lambda: node.inputs.received['skeletons'] == frames
                          and len(results.results) >= 4)
        got = results.snapshot()
    finally:
        spin.stop()
        client.destroy_node()
        node.destroy_node()
    names = {f'action {i}' for i in range(5)}
    for r in got:
        assert r['model_type'] == 'cnn2d' and r['object_mode'] == 'most_relevant'
        assert set(r['scores']) == names and r['label'] in names
        assert math.isclose(sum(r['scores'].values()), 1.0, abs_tol=1e-6)
        assert r['persons'] == 2 and r['object_frames'] > 0 and r['frames'] >= 5
        assert r['model'].startswith('cnn2d_small-')


def test_infer_bag_with_a_cnn2d_checkpoint_equals_online_replay(ros_context, tmp_path,
                                                                cnn2d_checkpoint):
    demo = tmp_path / 'demo.mcap'
    demo_bag.make_demo_bag(demo, seconds=4.0, seed=1)
    overrides = [Parameter(k, value=v) for k, v in PARAMS.items()]
    overrides += [Parameter('model_path', value=str(cnn2d_checkpoint)),
                  Parameter('use_sim_time', value=True)]
    ns = 'cnn2d_sim'
    node = RecognizerNode(context=ros_context, namespace=ns, parameter_overrides=overrides)
    client = rclpy.create_node(f'{ns}_client', namespace=ns, context=ros_context)
    results = ResultCollector(client)
    spin = SpinThread(node, client)
    try:
        assert wait_until(results.matched)
        play = subprocess.run(
            [sys.executable, '-m', 'skobj_ros', 'replay', str(demo), '--clock',
             '--wait-for-subscribers', '20', '--topics', '/skeletons', '/objects',
             '--remap', f'/skeletons:=/{ns}/skeletons', '--remap', f'/objects:=/{ns}/objects'],
            cwd=ROOT, env=dict(os.environ), stdin=subprocess.DEVNULL, capture_output=True,
            text=True, timeout=120)
        assert play.returncode == 0, play.stderr
        assert wait_until(lambda: node.worker.idle()
                          and len(results.snapshot()) == node.inputs.windows)
        online = results.snapshot()
    finally:
        spin.stop()
        client.destroy_node()
        node.destroy_node()
    params = offline.resolve_params(dict(PARAMS, model_path=str(cnn2d_checkpoint)))
    with open_bag(demo) as bag:
        report = offline.infer_bag(bag, offline.build_recognizer(params))
    by_stamp = {r['stamp']: r for r in report.results}
    assert len(report.results) == 8 and len(online) >= 5, [r['stamp'] for r in online]
    assert all(r['model_type'] == 'cnn2d' for r in report.results)
    for r in online:
        o = by_stamp[r['stamp']]
        assert (r['label'], r['window_start'], r['frames'], r['object_frames'],
                r['model_type']) == (o['label'], o['window_start'], o['frames'],
                                     o['object_frames'], o['model_type'])
        assert max(abs(r['scores'][k] - o['scores'][k]) for k in o['scores']) < 1e-5
