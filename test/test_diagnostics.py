"""The health report: levels and thresholds (pure), and /diagnostics from a live node."""

import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosharness import objects_msg, RELIABLE, skeleton_msg, SpinThread, wait_until
from skobj_ros.core.diagnostics import Diagnostics, ERROR, OK, RingBuffer, Thresholds, WARN
from skobj_ros.core.inputs import NodeState
from skobj_ros.messages.clouds import objects_to_cloud
from skobj_ros.nodes.recognizer_node import RecognizerNode


def state(**kw):
    base = {'received': {}, 'rejected': {}, 'skipped': {}, 'windows': 0, 'skeleton_age': 0.1,
            'object_age': 0.1, 'stride_sec': 0.5}
    base.update(kw)
    return NodeState(**base)


def report(after, before=None, dt=1.0, **kw):
    """Return {component: Status} for one period from ``before`` to ``after``."""
    diag = Diagnostics('recognizer', now=0.0, **kw)
    diag.report(0.0, before or state())
    return {s.name.split(': ')[1]: s for s in diag.report(dt, after)}


def values(status):
    return dict(status.values)


def kv_dict(key_values):
    return {kv.key: kv.value for kv in key_values}


# --- pure: levels and thresholds ------------------------------------------------------------

def test_healthy_stream_is_ok_with_rates_over_the_period():
    before = state(received={'skeletons': 100, 'objects': 50}, windows=4,
                   skipped={'too_few_frames': 1})
    after = state(received={'skeletons': 160, 'objects': 80}, windows=8,
                  skipped={'too_few_frames': 1})
    out = report(after, before, dt=2.0)
    assert {name: s.level for name, s in out.items()} == {
        'inputs': OK, 'windows': OK, 'inference': OK, 'objects': OK}
    assert out['inputs'].name == 'recognizer: inputs'
    v = values(out['inputs'])
    assert float(v['skeletons_hz']) == 30.0 and float(v['objects_hz']) == 15.0
    assert v['skeletons_received'] == '160'
    assert float(values(out['windows'])['windows_hz']) == 2.0
    assert values(out['windows'])['skipped/too_few_frames'] == '1'


@pytest.mark.parametrize('bad,level', [(0, OK), (1, WARN), (49, WARN), (50, ERROR), (100, ERROR)])
def test_rejected_share_of_a_topic_sets_the_inputs_level(bad, level):
    after = state(received={'skeletons': 100 - bad, 'objects': 100},
                  rejected={('skeletons', 'truncated'): bad} if bad else {})
    out = report(after)
    assert out['inputs'].level == level, out['inputs'].message
    if bad:
        assert values(out['inputs'])['rejected/skeletons/truncated'] == str(bad)
        assert f'{bad}% of skeletons messages rejected' in out['inputs'].message


def test_old_rejections_do_not_keep_warning():
    before = state(received={'skeletons': 100}, rejected={('objects', 'index_range'): 7})
    after = state(received={'skeletons': 130}, rejected={('objects', 'index_range'): 7})
    out = report(after, before)
    assert out['inputs'].level == OK
    assert values(out['inputs'])['rejected/objects/index_range'] == '7'


@pytest.mark.parametrize('age,level', [(0.5, OK), (2.5, WARN), (None, WARN)])
def test_skeleton_silence_warns(age, level):
    out = report(state(skeleton_age=age), thresholds=Thresholds(input_timeout_sec=2.0))
    assert out['inputs'].level == level
    if age is None:
        assert 'no skeleton messages' in out['inputs'].message


def test_window_levels():
    failed = report(state(windows=3, skipped={'error': 1}, received={'skeletons': 30}))
    assert failed['windows'].level == ERROR and 'failed' in failed['windows'].message
    busy = report(state(windows=1, skipped={'busy': 3}, received={'skeletons': 30}))
    assert busy['windows'].level == WARN and 'slower than the stride' in busy['windows'].message
    sparse = report(state(skipped={'too_few_frames': 2}, received={'skeletons': 4}, min_frames=8))
    assert sparse['windows'].level == WARN and 'fewer than 8 frames' in sparse['windows'].message
    idle = report(state(skipped={'no_fresh_skeletons': 2}))
    assert idle['windows'].level == OK and 'idle' in idle['windows'].message


def test_inference_percentiles_and_stride_budget():
    diag = Diagnostics('r', now=0.0)
    for ms in range(1, 101):
        diag.record_window(float(ms), 2.0 * ms)
    out = {s.name: s for s in diag.report(1.0, state(stride_sec=0.5))}
    v = values(out['r: inference'])
    assert float(v['inference_ms_p50']) == pytest.approx(50.5)
    assert float(v['inference_ms_p95']) == pytest.approx(95.05)
    assert float(v['latency_ms_p95']) == pytest.approx(190.1)
    assert out['r: inference'].level == OK
    out = {s.name: s for s in diag.report(2.0, state(stride_sec=0.05))}
    assert out['r: inference'].level == WARN
    assert 'exceeds the stride' in out['r: inference'].message


def test_ring_buffer_is_bounded_and_keeps_the_newest():
    ring = RingBuffer(size=10)
    assert ring.percentiles() is None
    for v in range(1000):
        ring.add(v)
    assert len(ring) == 10 and ring.size == 10
    assert ring.percentiles((0, 100)) == [990.0, 999.0]


def test_object_stream_levels():
    silent = report(state(object_age=3.0, object_timeout_sec=1.0))
    assert silent['objects'].level == WARN
    assert 'skeletons only' in silent['objects'].message
    assert values(silent['objects'])['status'] == 'silent'
    never = report(state(object_age=None))
    assert never['objects'].level == WARN and 'no object message yet' in never['objects'].message
    unused = report(state(object_age=None, objects_used=False))
    assert unused['objects'].level == OK and values(unused['objects'])['status'] == 'unused'
    fine = report(state(object_age=0.2, received={'objects': 30}))
    assert fine['objects'].level == OK and values(fine['objects'])['status'] == 'ok'


# --- the node publishes it ------------------------------------------------------------------

class DiagnosticsListener:
    """Keep the DiagnosticArrays one node publishes on /diagnostics."""

    def __init__(self, client, hardware_id):
        self.hardware_id = hardware_id
        self.arrays = []
        self._lock = threading.Lock()
        self.sub = client.create_subscription(DiagnosticArray, '/diagnostics', self._on,
                                              RELIABLE)

    def _on(self, msg):
        if msg.status and msg.status[0].hardware_id == self.hardware_id:
            with self._lock:
                self.arrays.append(msg)

    def latest(self):
        """Return {component: DiagnosticStatus} of the newest array, or None."""
        with self._lock:
            if not self.arrays:
                return None
            msg = self.arrays[-1]
        return {s.name.split(': ')[1]: s for s in msg.status}

    def count(self):
        with self._lock:
            return len(self.arrays)


@pytest.fixture
def live(ros_context, small_checkpoint, request):
    made = []

    def make(cli_args=None, **params):
        name = f'diag_{request.node.name[5:25]}_{len(made)}'
        params = {'model_path': str(small_checkpoint), 'stride_sec': 0.2, 'window_sec': 1.0,
                  'min_frames': 5, 'warmup': False, 'object_timeout_sec': 0.5,
                  'diagnostics_period_sec': 0.1, **params}
        node = RecognizerNode(context=ros_context, namespace=name, cli_args=cli_args,
                              parameter_overrides=[Parameter(k, value=v)
                                                   for k, v in params.items()])
        client = rclpy.create_node(f'{name}_client', context=ros_context)
        listener = DiagnosticsListener(client, node.get_fully_qualified_name())
        spin = SpinThread(node, client)
        made.append((node, client, spin))
        return node, listener
    yield make
    for node, client, spin in made:
        spin.stop()
        client.destroy_node()
        node.destroy_node()


def test_node_reports_rejections_by_reason_and_silent_objects(live):
    node, diag = live()
    assert wait_until(lambda: diag.count() >= 1)
    first = diag.latest()
    assert set(first) == {'inputs', 'windows', 'inference', 'objects', 'parameters'}
    assert first['parameters'].level == DiagnosticStatus.OK  # no unknown overrides
    assert first['inputs'].level == DiagnosticStatus.WARN  # nothing received yet
    assert first['inputs'].name == f'{node.get_fully_qualified_name()[1:]}: inputs'

    rng = np.random.default_rng(0)
    t0 = time.time()
    for i in range(40):  # the subscription callbacks, as the executor would call them
        node.on_skeletons(skeleton_msg(t0 + i / 30, rng=rng))
        if i % 8 == 0:
            bad = skeleton_msg(t0 + i / 30 + 0.01, rng=rng)
            bad.data = bytes(bad.data[:-3])
            node.on_skeletons(bad)
            node.on_objects(objects_to_cloud([[900, 500]], [0.8], [9], t0 + i / 30))

    def reported():
        d = diag.latest()
        v = kv_dict(d['inputs'].values)
        return (v.get('rejected/skeletons/truncated') == '5'
                and v.get('rejected/objects/index_range') == '5'
                and v.get('skeletons_received') == '40'
                and d['objects'].level == DiagnosticStatus.WARN) and d
    d = wait_until(reported)
    assert d, diag.latest()
    assert 'skeletons only' in d['objects'].message
    assert kv_dict(d['objects'].values)['status'] == 'silent'
    # the recognizer keeps classifying skeleton-only windows meanwhile
    assert wait_until(lambda: kv_dict(diag.latest()['inference'].values)['samples'] != '0')
    inference = kv_dict(diag.latest()['inference'].values)
    assert float(inference['inference_ms_p50']) > 0
    assert float(inference['inference_ms_p95']) >= float(inference['inference_ms_p50'])

    # Objects come back: the objects status returns to OK.
    t1 = time.time()
    for i in range(10):
        node.on_skeletons(skeleton_msg(t1 + i / 30, rng=rng))
        node.on_objects(objects_msg(t1 + i / 30, rng=rng))
    assert wait_until(lambda: diag.latest()['objects'].level == DiagnosticStatus.OK)
    assert kv_dict(diag.latest()['objects'].values)['status'] == 'ok'


def test_diagnostics_keep_coming_while_sim_time_is_paused(live):
    # Sim time with no /clock publisher (remapped away from any other test's): time stands at 0.
    node, diag = live(use_sim_time=True, cli_args=['--ros-args', '-r', '/clock:=/no_clock_here'])
    assert wait_until(lambda: diag.count() >= 3)
    with diag._lock:
        stamps = [a.header.stamp for a in diag.arrays]
    assert all(s.sec == 0 and s.nanosec == 0 for s in stamps)
    assert node.get_clock().now().nanoseconds == 0
