"""
The recognizer as a lifecycle node, driven through its standard services.

Each test starts the node with ``autostart:=false`` and moves it with an
in-process client of ``recognizer/change_state``, ``recognizer/get_state`` and
``recognizer/get_available_transitions``, as ``ros2 lifecycle`` would.
"""

import os
from pathlib import Path
import re
import subprocess
import sys
import time

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosharness import (objects_msg, RELIABLE, ResultCollector, skeleton_msg, SpinThread,
                        wait_until)
from sensor_msgs.msg import PointCloud2
from skobj_ros.nodes.recognizer_node import RecognizerNode

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent


class LifecycleClient:
    """Calls a recognizer's lifecycle services from a node of its own."""

    def __init__(self, node, target):
        self.change = node.create_client(ChangeState, f'{target}/change_state')
        self.state = node.create_client(GetState, f'{target}/get_state')
        self.transitions = node.create_client(GetAvailableTransitions,
                                              f'{target}/get_available_transitions')
        for client in (self.change, self.state, self.transitions):
            assert client.wait_for_service(timeout_sec=20), client.srv_name
        # A request sent before the server's reply writer has matched us can go unanswered:
        # ask for the state (harmless to repeat) until one reply comes, then the rest get through.
        assert wait_until(self._answered, timeout=60), 'no reply from get_state'

    def _answered(self):
        future = self.state.call_async(GetState.Request())
        return wait_until(future.done, timeout=2.0)

    @staticmethod
    def _call(client, request, timeout=60):
        future = client.call_async(request)
        assert wait_until(future.done, timeout=timeout), client.srv_name
        return future.result()

    def go(self, transition_id):
        """Request one transition; return the service's ``success``."""
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return self._call(self.change, request).success

    def go_many(self, requests, chunk=8):
        """
        Send ``requests`` (ids or labels) a few at a time; return their ``success`` answers.

        A chunk at a time: a burst larger than the service queue could lose
        requests in DDS, which would say nothing about the node.
        """
        answers = []
        for i in range(0, len(requests), chunk):
            futures = [self.change.call_async(ChangeState.Request(transition=(
                Transition(label=r) if isinstance(r, str) else Transition(id=r))))
                for r in requests[i:i + chunk]]
            assert wait_until(lambda: all(f.done() for f in futures), timeout=60), \
                [r for r, f in zip(requests[i:i + chunk], futures) if not f.done()]
            answers += [f.result().success for f in futures]
        return answers

    def get(self):
        """Return the label of the current state."""
        return self._call(self.state, GetState.Request()).current_state.label

    def available(self):
        """Return the labels of the transitions the current state allows."""
        response = self._call(self.transitions, GetAvailableTransitions.Request())
        return {t.transition.label for t in response.available_transitions}


class LogRecorder:
    """Replaces the node's logger and keeps (level, text) of every line."""

    def __init__(self):
        self.lines = []

    def __getattr__(self, level):
        return lambda text, **_: self.lines.append((level, text))


class Managed:
    """A recognizer waiting unconfigured, a client feeding it, and its lifecycle client."""

    def __init__(self, context, name, **params):
        params = {'autostart': False, 'stride_sec': 0.1, 'window_sec': 1.0, 'min_frames': 5,
                  'qos': 'reliable', 'warmup': False, **params}
        self.node = RecognizerNode(context=context, namespace=name, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        self.log = LogRecorder()
        self.node.get_logger = lambda: self.log
        self.client = rclpy.create_node(f'{name}_client', namespace=name, context=context)
        self.pub_sk = self.client.create_publisher(PointCloud2, 'skeletons', RELIABLE)
        self.pub_obj = self.client.create_publisher(PointCloud2, 'objects', RELIABLE)
        self.results = ResultCollector(self.client)
        self.spin = SpinThread(self.node, self.client)
        self.lifecycle = LifecycleClient(self.client, f'/{name}/recognizer')
        self.stamp = time.time()
        self.rng = np.random.default_rng(0)

    def publishers(self, topic):
        return self.client.count_publishers(f'{self.node.get_namespace()}/{topic}')

    def feed(self, frames):
        """Publish ``frames`` skeleton + object frames (stamps continue from the last call)."""
        for _ in range(frames):
            self.pub_sk.publish(skeleton_msg(self.stamp, rng=self.rng))
            self.pub_obj.publish(objects_msg(self.stamp, rng=self.rng))
            self.stamp += 1 / 30

    def received(self):
        return self.node.inputs.received.get('skeletons', 0)

    def close(self):
        self.spin.stop()
        self.client.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def managed(ros_context, small_checkpoint, request):
    made = []

    def make(**params):
        params.setdefault('model_path', str(small_checkpoint))
        made.append(Managed(ros_context, f'lc_{request.node.name[5:22]}_{len(made)}', **params))
        return made[-1]
    yield make
    for m in made:
        m.close()


def test_waits_unconfigured_then_each_transition_does_its_job(managed):
    m = managed()
    lc = m.lifecycle
    assert lc.get() == 'unconfigured'
    assert lc.available() == {'configure', 'shutdown'}
    assert m.publishers('action_result') == 0  # nothing is wired before configure

    assert lc.go(Transition.TRANSITION_CONFIGURE)
    assert lc.get() == 'inactive'
    assert lc.available() == {'activate', 'cleanup', 'shutdown'}
    assert wait_until(lambda: m.results.matched()
                      and m.pub_sk.get_subscription_count() == 1)
    m.feed(40)  # inactive: frames are taken in, no window is cut or published
    assert wait_until(lambda: m.received() == 40)

    assert lc.go(Transition.TRANSITION_ACTIVATE)
    assert lc.get() == 'active'
    m.feed(40)  # a burst can fall within one tick: one window, then fresh frames for another
    assert wait_until(lambda: len(m.results.snapshot()) >= 1)
    m.feed(20)
    assert wait_until(lambda: len(m.results.snapshot()) >= 2)

    assert lc.go(Transition.TRANSITION_DEACTIVATE)
    assert lc.get() == 'inactive'
    # The service answers once a window in flight is done: what came until now is all.
    published = len(m.results.snapshot()), len(m.results.labels)
    m.feed(60)
    assert wait_until(lambda: m.received() == 160)
    # Several stride periods of fresh frames: an active node would have published by now.
    deadline = time.monotonic() + 1.0
    assert not wait_until(lambda: time.monotonic() > deadline
                          and (len(m.results.snapshot()), len(m.results.labels)) != published,
                          timeout=1.5)
    assert (len(m.results.snapshot()), len(m.results.labels)) == published
    assert m.node.inputs.windows == published[0]

    assert lc.go(Transition.TRANSITION_ACTIVATE)  # back on: results again
    m.feed(40)
    assert wait_until(lambda: len(m.results.snapshot()) > published[0])
    assert lc.go(Transition.TRANSITION_DEACTIVATE)

    assert lc.go(Transition.TRANSITION_CLEANUP)
    assert lc.get() == 'unconfigured'
    assert m.node.core is None  # the model is freed
    assert wait_until(lambda: m.publishers('action_result') == 0)
    assert lc.go(Transition.TRANSITION_CONFIGURE)  # and can be loaded again
    assert lc.get() == 'inactive' and m.node.core is not None


def test_configure_time_parameters_change_only_while_unconfigured(managed, small_checkpoint):
    m = managed(model_path='/nonexistent/model.safetensors')
    lc = m.lifecycle
    assert not lc.go(Transition.TRANSITION_CONFIGURE)  # a bad model fails the transition
    assert lc.get() == 'unconfigured'
    errors = [text for level, text in m.log.lines if level == 'error']
    assert len(errors) == 1 and 'configure failed' in errors[0], m.log.lines
    assert 'model.safetensors' in errors[0] and '\n' not in errors[0]
    # Unconfigured, the model may be replaced; then configure succeeds.
    assert m.node.set_parameters([Parameter('model_path', value=str(small_checkpoint))])[0] \
        .successful
    assert lc.go(Transition.TRANSITION_CONFIGURE) and lc.get() == 'inactive'
    result = m.node.set_parameters([Parameter('model_path', value='/other.safetensors')])[0]
    assert not result.successful and 'model_path' in result.reason
    assert m.node.get_parameter('model_path').value == str(small_checkpoint)


@pytest.mark.parametrize('start', ['unconfigured', 'inactive', 'active'])
def test_shutdown_works_from_every_state(managed, start):
    m = managed()
    lc = m.lifecycle
    steps = {'unconfigured': [], 'inactive': [Transition.TRANSITION_CONFIGURE],
             'active': [Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE]}[start]
    for step in steps:
        assert lc.go(step)
    assert lc.get() == start
    shutdown = {'unconfigured': Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
                'inactive': Transition.TRANSITION_INACTIVE_SHUTDOWN,
                'active': Transition.TRANSITION_ACTIVE_SHUTDOWN}[start]
    assert lc.go(shutdown)
    assert lc.get() == 'finalized'
    assert m.node.finished.done()  # main() returns on this
    assert wait_until(lambda: m.publishers('action_result') == 0)


def test_process_with_a_bad_model_keeps_running_unconfigured_until_shut_down(ros_context):
    cmd = [sys.executable, '-m', 'skobj_ros', 'recognizer', '--ros-args',
           '-r', '__ns:=/lc_proc', '-p', 'autostart:=false',
           '-p', 'model_path:=/nonexistent/bad.safetensors']
    proc = subprocess.Popen(cmd, cwd=ROOT, env=dict(os.environ), stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    client = rclpy.create_node('lc_proc_client', context=ros_context)
    spin = SpinThread(client)
    try:
        lc = LifecycleClient(client, '/lc_proc/recognizer')
        assert lc.get() == 'unconfigured'
        assert not lc.go(Transition.TRANSITION_CONFIGURE)
        assert lc.get() == 'unconfigured' and proc.poll() is None
        assert lc.go(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
        _, err = proc.communicate(timeout=20)
    finally:
        spin.stop()
        client.destroy_node()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert 'Traceback' not in err
    failed = [line for line in err.splitlines() if 'configure failed' in line]
    assert len(failed) == 1 and 'bad.safetensors' in failed[0], err


#: What each resting state offers (rcl's lifecycle state machine).
VALID = {'unconfigured': {1: 'configure', 5: 'shutdown'},
         'inactive': {2: 'cleanup', 3: 'activate', 6: 'shutdown'},
         'active': {4: 'deactivate', 7: 'shutdown'}}
LABELS = ['configure', 'cleanup', 'activate', 'deactivate', 'create', 'destroy', 'bogus',
          'unconfigured_shutdown', 'transition_success', 'transition_error']


def invalid_requests(state):
    """Every transition id 0-255 and a set of labels that ``state`` does not offer."""
    return ([i for i in range(256) if i not in VALID[state]]
            + [label for label in LABELS if label not in VALID[state].values()])


def sweep(lc, state):
    """Send every request ``state`` rejects; assert each is answered false and nothing moved."""
    requests = invalid_requests(state)
    answers = lc.go_many(requests)
    assert not any(answers), [r for r, a in zip(requests, answers) if a]
    assert lc.get() == state
    return len(requests)


def test_every_invalid_transition_in_every_state_is_answered_and_changes_nothing(managed):
    m = managed()
    lc = m.lifecycle
    waiting = [t for level, t in m.log.lines if 'waiting unconfigured' in t]
    assert waiting == []  # the recorder replaced the logger after the constructor's line
    rejected = 0
    for state, step in (('unconfigured', Transition.TRANSITION_CONFIGURE),
                        ('inactive', Transition.TRANSITION_ACTIVATE), ('active', None)):
        rejected += sweep(lc, state)
        # One WARN line per rejected request, naming the request and the state.
        warnings = [t for level, t in m.log.lines if level == 'warning' and 'rejected' in t]
        assert len(warnings) == rejected, warnings[-3:]
        assert f"state '{state}'" in warnings[-1]
        if step is not None:
            assert lc.go(step)
    # Still active and still publishing after 270 bad requests.
    assert wait_until(lambda: m.results.matched() and m.pub_sk.get_subscription_count() == 1)
    m.feed(40)
    assert wait_until(lambda: len(m.results.snapshot()) >= 1)
    assert not m.node.finished.done()


def test_a_request_while_a_transition_runs_is_answered_false(managed):
    m = managed()
    seen = []
    configure = m.node.configure

    def configure_and_meanwhile_ask():  # a second client's requests arrive mid-transition
        for transition in (Transition(id=Transition.TRANSITION_ACTIVATE), Transition(id=99),
                           Transition(label='shutdown')):
            response = m.node.on_change_state_request(
                ChangeState.Request(transition=transition), ChangeState.Response())
            seen.append((response.success, m.node.lifecycle_state()))
        configure()
    m.node.configure = configure_and_meanwhile_ask
    assert m.lifecycle.go(Transition.TRANSITION_CONFIGURE)
    assert seen == [(False, 'configuring')] * 3
    assert m.lifecycle.get() == 'inactive' and not m.node.finished.done()
    busy = [t for level, t in m.log.lines if 'a transition is running' in t]
    assert len(busy) == 3


def test_shutdown_by_label_works_from_every_state(managed):
    for start, steps in (('unconfigured', []), ('inactive', [1]), ('active', [1, 3])):
        m = managed()
        for step in steps:
            assert m.lifecycle.go(step)
        assert m.lifecycle.get() == start
        assert m.lifecycle.go_many(['shutdown']) == [True]
        assert m.lifecycle.get() == 'finalized' and m.node.finished.done()
        assert m.lifecycle.go_many([1, 'shutdown', 'configure']) == [False] * 3


def run_docs_client(ns):
    """Run docs/lifecycle.md's Python client against the node in namespace ``ns``."""
    text = (ROOT / 'docs' / 'lifecycle.md').read_text()
    code = re.search(r'```python\n(.*?)```', text, re.S).group(1)
    code = code.replace("'/recognizer/", f"'{ns}/recognizer/")
    proc = subprocess.run([sys.executable, '-c', code], cwd=ROOT, env=dict(os.environ),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def _start_process(ns, small_checkpoint, *params, stderr=subprocess.PIPE):
    cmd = [sys.executable, '-m', 'skobj_ros', 'recognizer', '--ros-args', '-r', f'__ns:={ns}',
           '-p', f'model_path:={small_checkpoint}', '-p', 'warmup:=false', '-p', 'qos:=reliable',
           '-p', 'stride_sec:=0.1', '-p', 'window_sec:=1.0', '-p', 'min_frames:=5', *params]
    return subprocess.Popen(cmd, cwd=ROOT, env=dict(os.environ), stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=stderr, text=True)


@pytest.mark.parametrize('started', ['unconfigured', 'active'])
def test_process_survives_every_invalid_request_and_exits_0_on_shutdown(
        ros_context, small_checkpoint, started, tmp_path):
    ns = f'/lc_sweep_{started}'
    # Its log goes to a file: hundreds of WARN lines would fill a pipe nobody reads yet.
    log = tmp_path / 'stderr.txt'
    with open(log, 'w') as stderr:
        proc = _start_process(ns, small_checkpoint, '-p', f'autostart:={started == "active"}',
                              stderr=stderr)
    client = rclpy.create_node(f'lc_sweep_{started}_client', namespace=ns, context=ros_context)
    results = ResultCollector(client)
    pub_sk = client.create_publisher(PointCloud2, 'skeletons', RELIABLE)
    pub_obj = client.create_publisher(PointCloud2, 'objects', RELIABLE)
    spin = SpinThread(client)
    try:
        lc = LifecycleClient(client, f'{ns}/recognizer')
        rejected = 0
        if started == 'unconfigured':
            rejected += sweep(lc, 'unconfigured')
            assert proc.poll() is None
            assert lc.go(Transition.TRANSITION_CONFIGURE)
            rejected += sweep(lc, 'inactive')
            assert proc.poll() is None
            shutdown = Transition(id=Transition.TRANSITION_INACTIVE_SHUTDOWN)
        else:
            # The documented client reads the state first: against an autostarted node it
            # sends nothing and reports active (docs/lifecycle.md, "Driving it from Python").
            assert run_docs_client(ns) == 'recognizer: active'
            rejected += sweep(lc, 'active')
            # still recognizing: a window comes out after the sweep
            assert wait_until(lambda: results.matched()
                              and pub_sk.get_subscription_count() == 1, timeout=30)
            rng, t0 = np.random.default_rng(0), time.time()
            for i in range(40):
                pub_sk.publish(skeleton_msg(t0 + i / 30, rng=rng))
                pub_obj.publish(objects_msg(t0 + i / 30, rng=rng))
            assert wait_until(lambda: len(results.snapshot()) >= 1, timeout=20)
            shutdown = Transition(label='shutdown')
        future = lc.change.call_async(ChangeState.Request(transition=shutdown))
        assert wait_until(future.done, timeout=30) and future.result().success
        proc.communicate(timeout=20)
    finally:
        spin.stop()
        client.destroy_node()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    err = log.read_text()
    assert proc.returncode == 0, err
    assert 'Traceback' not in err and 'RCLError' not in err
    assert 'No transition matching' not in err  # checked before rcl is asked
    lines = [line for line in err.splitlines() if 'change_state' in line and 'rejected' in line]
    assert len(lines) == rejected, err[-2000:]
    waiting = [line for line in err.splitlines() if 'waiting unconfigured' in line]
    assert len(waiting) == (started == 'unconfigured'), err[-2000:]
    if waiting:
        assert f'call {ns}/recognizer/change_state configure' in waiting[0]
