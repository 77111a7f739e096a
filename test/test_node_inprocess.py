"""The recognizer node on real rclpy, driven by publishers in the same process."""

import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosharness import (objects_msg, RELIABLE, ResultCollector, skeleton_msg, SpinThread,
                        wait_until)
from sensor_msgs.msg import PointCloud2
from skobj_ros import paths
from skobj_ros.nodes.recognizer_node import RecognizerNode, StartupError

pytestmark = pytest.mark.ros

RESULT_KEYS = {'schema', 'stamp', 'window_start', 'label', 'score', 'scores', 'frames',
               'persons', 'latency_ms', 'model', 'object_frames', 'object_mode', 'modality'}


class Cell:
    """A recognizer plus a client node that feeds it and collects its results."""

    def __init__(self, context, checkpoint, name, **params):
        params = {'model_path': str(checkpoint), 'stride_sec': 0.2, 'window_sec': 1.0,
                  'min_frames': 5, 'qos': 'reliable', 'object_timeout_sec': 0.3, **params}
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.node = RecognizerNode(context=context, namespace=name,
                                   parameter_overrides=overrides)
        self.client = rclpy.create_node(f'{name}_client', namespace=name, context=context)
        self.pub_sk = self.client.create_publisher(PointCloud2, 'skeletons', RELIABLE)
        self.pub_obj = self.client.create_publisher(PointCloud2, 'objects', RELIABLE)
        self.results = ResultCollector(self.client)
        self.spin = SpinThread(self.node, self.client)
        # Matched in both directions before anything is published (reliable QoS loses
        # nothing after that).
        assert wait_until(lambda: self.pub_sk.get_subscription_count() == 1
                          and self.pub_obj.get_subscription_count() == 1
                          and self.node.subscriptions_by_camera[''][0].get_publisher_count() == 1
                          and self.node.subscriptions_by_camera[''][1].get_publisher_count() == 1
                          and self.results.matched())

    def close(self):
        self.spin.stop()
        self.client.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def cell(ros_context, small_checkpoint, request):
    made = []

    def make(**params):
        made.append(Cell(ros_context, small_checkpoint, f'cell_{request.node.name[5:20]}'
                         f'_{len(made)}', **params))
        return made[-1]
    yield make
    for c in made:
        c.close()


def stream(cell, seconds, fps=30.0, objects=True, bad_every=0):
    """Publish a paced skeleton (+ object) stream; return (first, last) stamps and bad count."""
    rng = np.random.default_rng(1)
    n = int(seconds * fps)
    t0 = time.time()
    bad = 0
    for i in range(n):
        stamp = t0 + i / fps
        cell.pub_sk.publish(skeleton_msg(stamp, rng=rng))
        if objects:
            cell.pub_obj.publish(objects_msg(stamp, rng=rng))
        if bad_every and i % bad_every == 0:
            broken = skeleton_msg(stamp + 0.5 / fps, rng=rng)
            broken.data = bytes(broken.data[:-3])  # truncated
            cell.pub_sk.publish(broken)
            cell.pub_obj.publish(objects_msg(stamp, rng=rng, num_classes=50))
            bad += 1
        # Pace like a camera; the assertions below never depend on this timing.
        time.sleep(max(0.0, t0 + (i + 1) / fps - time.time()))
    return t0, t0 + (n - 1) / fps, n, bad


def settle(c, received):
    """Wait until ``received`` skeleton frames are in and every window of them is published."""
    assert wait_until(lambda: c.node.inputs.received['skeletons'] == received)
    # Once every frame is in and one tick found nothing new, the last window has been cut.
    ticks = c.node.inputs.skipped['no_fresh_skeletons']
    assert wait_until(lambda: c.node.inputs.skipped['no_fresh_skeletons'] > ticks)
    assert wait_until(lambda: c.node.worker.idle()
                      and len(c.results.snapshot()) == c.node.inputs.windows)
    return c.results.snapshot()


def test_stream_gives_one_result_per_stride_with_valid_schema(cell):
    c = cell()
    first, last, n, _ = stream(c, 3.0)
    results = settle(c, n)
    assert len(results) >= 3
    names = set(c.node.core.meta.class_names)
    for r in results:
        assert RESULT_KEYS <= set(r)
        assert r['schema'] == 'skobj_ros/action_result/2'
        assert set(r['scores']) == names and r['label'] in names
        assert math.isclose(sum(r['scores'].values()), 1.0, abs_tol=1e-6)
        assert r['score'] == max(r['scores'].values())
        assert first - 1e-6 <= r['window_start'] <= r['stamp'] <= last + 1e-6
        assert r['stamp'] - r['window_start'] <= 1.0 + 1e-6
        assert 5 <= r['frames'] <= 31 and r['persons'] == 1
        assert r['object_frames'] > 0 and r['latency_ms'] >= 0
        assert r['model'] == c.node.core.checkpoint_id
    # One window per tick, each ending on a newer frame than the one before (none repeated).
    stamps = [r['stamp'] for r in results]
    assert stamps == sorted(set(stamps))
    assert c.results.labels[:len(results)] == [r['smoothed_label'] for r in results]
    # No fresh skeletons after the stream: no more labels (no stale results).
    ticks = c.node.inputs.skipped['no_fresh_skeletons']
    assert wait_until(lambda: c.node.inputs.skipped['no_fresh_skeletons'] >= ticks + 3)
    assert len(c.results.snapshot()) == len(results) == c.node.inputs.windows


def test_silent_object_stream_degrades_to_skeleton_only_and_recovers(cell):
    c = cell()
    _, _, n, _ = stream(c, 1.2, objects=False)
    results = settle(c, n)
    assert results and all(r['object_frames'] == 0 for r in results)
    assert c.node.inputs.objects_silent  # what /diagnostics reports
    before = len(results)
    stream(c, 1.2, objects=True)
    assert wait_until(lambda: any(r['object_frames'] > 0
                                  for r in c.results.snapshot()[before:]))
    assert not c.node.inputs.objects_silent


def test_malformed_messages_are_rejected_while_good_ones_flow(cell):
    c = cell()
    first, last, n, bad = stream(c, 2.0, bad_every=4)
    assert wait_until(lambda: c.node.inputs.received['skeletons'] == n
                      and sum(c.node.inputs.rejected.values()) == 2 * bad)
    assert c.node.inputs.rejected[('skeletons', 'truncated')] == bad
    assert c.node.inputs.rejected[('objects', 'index_range')] == bad
    assert c.node.inputs.received['objects'] == n
    results = settle(c, n)
    assert results
    for r in results:
        # every window holds only good frames: at most one per 1/30 s
        assert r['frames'] <= 31


def test_runtime_parameters_are_validated(cell):
    c = cell()
    node = c.node
    res = node.set_parameters([Parameter('stride_sec', value=-1.0)])[0]
    assert not res.successful and 'stride_sec' in res.reason
    assert node.get_parameter('stride_sec').value == 0.2
    res = node.set_parameters([Parameter('object_mode', value='bogus')])[0]
    assert not res.successful and 'object_mode' in res.reason
    res = node.set_parameters([Parameter('model_path', value='/x')])[0]
    assert not res.successful
    res = node.set_parameters([Parameter('object_mode', value='most_relevant'),
                               Parameter('stride_sec', value=0.25)])[0]
    assert res.successful
    assert node.core.object_mode == 'most_relevant'
    assert node.core.config.stride_sec == 0.25
    assert math.isclose(node.timer.timer_period_ns, 0.25e9)


def test_action_publishes_the_smoothed_decision(cell):
    c = cell(smoothing_windows=3, smoothing_mode='mean')  # the formula below is mean's
    _, _, n, _ = stream(c, 3.0)
    results = settle(c, n)
    assert len(results) >= 4  # fewer than 15 ticks when busy; the test holds for any count
    names = c.node.core.meta.class_names
    probs = np.array([[r['scores'][k] for k in names] for r in results])
    for i, r in enumerate(results):
        # raw fields stay this window's own; smoothed = mean of the last (up to) 3 windows
        assert r['label'] == names[int(np.argmax(probs[i]))]
        mean = probs[max(0, i - 2):i + 1].mean(axis=0)
        assert r['smoothing_windows'] == min(3, i + 1)
        assert r['smoothed_label'] == names[int(np.argmax(mean))]
        assert math.isclose(r['smoothed_score'], mean.max(), rel_tol=1e-9)
        # the estimated start of the published action: a window stamp, never in the future
        assert r['action_started'] in [x['stamp'] for x in results[:i + 1]]
        if i and r['smoothed_label'] == results[i - 1]['smoothed_label']:
            assert r['action_started'] == results[i - 1]['action_started']
    assert c.results.labels[:len(results)] == [r['smoothed_label'] for r in results]
    # runtime: a threshold no window reaches publishes the unknown label on action only
    res = c.node.set_parameters([Parameter('min_score', value=1.0),
                                 Parameter('unknown_label', value='idle'),
                                 Parameter('switch_margin', value=2.0)])[0]
    assert res.successful, res.reason
    assert c.node.core.smoother.switch_margin == 2.0  # every smoother setting reaches the core
    for name, bad in (('smoothing_windows', 0), ('min_score', 1.5), ('unknown_label', ' '),
                      ('switch_margin', 0.5)):
        res = c.node.set_parameters([Parameter(name, value=bad)])[0]
        assert not res.successful and name in res.reason
    _, _, m, _ = stream(c, 1.5)
    later = settle(c, n + m)[len(results):]
    assert later and all(r['smoothed_label'] == 'idle' and r['label'] in names for r in later)
    assert c.results.labels[len(results):len(results) + len(later)] == ['idle'] * len(later)


def test_no_model_refuses_to_start_with_help(ros_context, monkeypatch):
    monkeypatch.setattr(paths, 'default_model_path', lambda: None)
    with pytest.raises(StartupError, match='make-checkpoint'):
        RecognizerNode(context=ros_context, namespace='nomodel')


def _capture(node, level='warning'):
    """Return the list that ``node``'s log lines of ``level`` go to from now on."""
    lines = []
    setattr(node.get_logger(), level, lambda text, **_: lines.append(text))
    return lines


def test_another_node_of_the_same_full_name_is_warned_about_once(ros_context):
    unconfigured = [Parameter('autostart', value=False)]
    a, b, alone = (RecognizerNode(context=ros_context, namespace=ns,
                                  parameter_overrides=unconfigured)
                   for ns in ('/twin', '/twin', '/not_twin'))
    said = {node: _capture(node) for node in (a, b, alone)}
    spin = SpinThread(a, b, alone)
    try:
        assert wait_until(lambda: said[a] and said[b], timeout=30)
        assert wait_until(lambda: a.name_timer.is_canceled() and b.name_timer.is_canceled())
        assert not alone.name_timer.is_canceled()
    finally:
        spin.stop()
        for node in (a, b, alone):
            node.destroy_node()
    line = ('another node is also named /twin/recognizer: both answer its services and '
            'publish on the same topics and /diagnostics names; start one of them under another '
            'name, e.g. recognizer --ros-args -r __node:=recognizer_2')
    assert said[a] == [line] and said[b] == [line]
    assert said[alone] == []


def test_a_node_hearing_nothing_warns_once_naming_the_topics_that_have_publishers(
        ros_context, small_checkpoint):
    node = RecognizerNode(context=ros_context, namespace='/deaf', parameter_overrides=[
        Parameter('model_path', value=str(small_checkpoint)), Parameter('num_threads', value=1),
        Parameter('input_warn_sec', value=3600.0),
        Parameter('diagnostics_period_sec', value=0.1)])
    cam = rclpy.create_node('camera', namespace='/deaf_cam', context=ros_context)
    for name in ('skeletons', 'objects'):
        cam.create_publisher(PointCloud2, name, RELIABLE)
    warned = _capture(node)
    checks = []
    check = node._check_inputs
    node._check_inputs = lambda: (checks.append(1), check())
    spin = SpinThread(node, cam)
    try:
        # The graph shows the camera first; then the silence is short enough to be warned about.
        assert wait_until(lambda: node.count_publishers('/deaf_cam/skeletons') == 1
                          and node.count_publishers('/deaf_cam/objects') == 1)
        assert node.topics_line() == 'in /deaf/skeletons, /deaf/objects; out /deaf/action, ' \
                                     '/deaf/action_result'
        assert node.set_parameters([Parameter('input_warn_sec', value=0.5)])[0].successful
        assert wait_until(lambda: warned, timeout=30)
        seen = len(checks)
        assert wait_until(lambda: len(checks) >= seen + 5)
        assert warned == [
            'no input for 0.5 s on /deaf/skeletons, /deaf/objects (nothing publishes them); '
            'nearest PointCloud2 topics with a publisher: /deaf_cam/skeletons, '
            '/deaf_cam/objects (remap -r skeletons:=TOPIC, or start the node in their '
            'namespace: -r __ns:=NAMESPACE)']
        # A message ends the episode; the next silence is warned about again.
        late = cam.create_publisher(PointCloud2, '/deaf/skeletons', RELIABLE)
        assert wait_until(lambda: late.get_subscription_count() == 1)
        late.publish(skeleton_msg(time.time()))
        # (the objects' silence after the skeleton is warned about too)
        assert wait_until(lambda: len([w for w in warned if w.startswith('no input')]) == 2,
                          timeout=30)
        deaf = [w for w in warned if w.startswith('no input')]
        assert deaf[1].startswith('no input for 0.5 s on /deaf/skeletons, /deaf/objects (1 '
                                  'publisher there, silent: check that they publish, and '
                                  'their QoS against qos:=sensor_data)')
    finally:
        spin.stop()
        cam.destroy_node()
        node.destroy_node()


def test_integers_for_double_parameters_are_taken_as_doubles(ros_context, tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    window_sec: 2\n    autostart: false\n')
    node = RecognizerNode(context=ros_context, namespace='/ints', cli_args=[
        '--ros-args', '--params-file', str(params), '-p', 'sync_slop:=0'])
    try:
        for name, want in (('window_sec', 2.0), ('sync_slop', 0.0)):  # params file, -p
            value = node.get_parameter(name).value
            assert value == want and isinstance(value, float), name
        result = node.set_parameters([Parameter('stride_sec', value=1)])[0]  # at runtime
        assert result.successful, result.reason
        assert node.get_parameter('stride_sec').value == 1.0
        assert not node.set_parameters([Parameter('stride_sec', value=0)])[0].successful
    finally:
        node.destroy_node()
