"""
Random sequences of lifecycle requests and parameter sets against a live recognizer.

Everything goes through the node's real services (``change_state``,
``get_state``, ``set_parameters``) from a client node, as another process on
the domain would send them: transition ids 0-255, labels valid and invalid,
parameters declared or misspelled with values of any type. After every step
the request was answered, the node still answers ``get_state`` in a resting
state, and a refused parameter change left the old value in force. A node
that reaches ``finalized`` (a shutdown was drawn) is replaced by a fresh one.
"""

import itertools
import math

from hypothesis import given, HealthCheck, Phase, settings, strategies as st
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import pytest
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.parameter import Parameter
from rosharness import SpinThread, wait_until
from skobj_ros.core.params import PARAMS
from skobj_ros.nodes.recognizer_node import RecognizerNode

pytestmark = pytest.mark.ros

LABELS = ['configure', 'cleanup', 'activate', 'deactivate', 'shutdown', 'create', 'destroy',
          'bogus', '', 'transition_success', 'transition_failure', 'transition_error']
NAMES = [p.name for p in PARAMS if p.name not in ('model_path', 'autostart')] + [
    'window_secs', 'stride', 'nope', 'use_sim_time']
CHOICES = sorted({c for p in PARAMS if p.choices for c in p.choices})

transition = st.one_of(st.integers(0, 255), st.sampled_from([1, 2, 3, 4, 1, 3]),
                       st.sampled_from(LABELS))
value = st.one_of(st.booleans(), st.integers(-3, 300),
                  st.floats(allow_nan=True, allow_infinity=True, width=64),
                  st.floats(0.01, 5.0), st.sampled_from(CHOICES), st.text(max_size=6),
                  st.lists(st.text(max_size=4), min_size=1, max_size=3))
step = st.one_of(st.tuples(st.just('transition'), transition),
                 st.tuples(st.just('param'), st.tuples(st.sampled_from(NAMES), value)))


def _same(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _value(node, name):
    """Return a declared parameter's value (None for a string array never set)."""
    return node.get_parameter_or(name, Parameter(name, value=None)).value


class Live:
    """A recognizer spun in this process and a client calling its services over DDS."""

    count = itertools.count()

    def __init__(self, context, checkpoint):
        self.context, self.checkpoint = context, checkpoint
        self.client = rclpy.create_node('fuzz_lc_client', context=context)
        self.node = self.spin = None
        self.fresh()

    def fresh(self):
        if self.node is not None:
            self.spin.stop()
            self.node.destroy_node()
        ns = f'fuzz_lc_{next(self.count)}'
        self.node = RecognizerNode(context=self.context, namespace=ns, parameter_overrides=[
            Parameter('model_path', value=str(self.checkpoint)),
            Parameter('autostart', value=False), Parameter('warmup', value=False),
            Parameter('backend', value='eager'), Parameter('qos', value='reliable')])
        target = f'/{ns}/recognizer'
        self.change = self.client.create_client(ChangeState, f'{target}/change_state')
        self.state = self.client.create_client(GetState, f'{target}/get_state')
        self.set = self.client.create_client(SetParameters, f'{target}/set_parameters')
        self.spin = SpinThread(self.node, self.client)
        for c in (self.change, self.state, self.set):
            assert c.wait_for_service(timeout_sec=20), c.srv_name
        # The first replies can be lost before the reply writer matched us: ask until one comes.
        assert wait_until(lambda: wait_until(self.state.call_async(GetState.Request()).done,
                                             timeout=2.0), timeout=60)

    def call(self, client, request):
        future = client.call_async(request)
        assert wait_until(future.done, timeout=60), f'no answer from {client.srv_name}'
        return future.result()

    def current(self):
        return self.call(self.state, GetState.Request()).current_state.label

    def close(self):
        self.spin.stop()
        self.client.destroy_node()
        self.node.destroy_node()


@pytest.fixture(scope='module')
def live(ros_context, small_checkpoint):
    cell = Live(ros_context, small_checkpoint)
    yield cell
    cell.close()


@settings(max_examples=50, deadline=None, derandomize=True, database=None,
          phases=(Phase.explicit, Phase.generate), suppress_health_check=list(HealthCheck))
@given(steps=st.lists(step, min_size=1, max_size=10))
def test_random_requests_are_always_answered_and_never_kill_the_node(live, steps):
    for kind, arg in steps:
        if kind == 'transition':
            t = Transition(label=arg) if isinstance(arg, str) else Transition(id=arg)
            self_state = live.current()
            answer = live.call(live.change, ChangeState.Request(transition=t))
            after = live.current()
            assert after in ('unconfigured', 'inactive', 'active', 'finalized')
            if not answer.success and after != 'unconfigured':
                # refused: nothing moved (a failed configure stays unconfigured too)
                assert after == self_state, (arg, self_state, after)
        else:
            name, new = arg
            declared = live.node.has_parameter(name)
            before = _value(live.node, name) if declared else None
            try:
                msg = Parameter(name, value=new).to_parameter_msg()
            except TypeError:
                continue
            result = live.call(live.set, SetParameters.Request(parameters=[msg])).results[0]
            if not result.successful and declared:
                assert _same(_value(live.node, name), before), (name, new)
            assert live.current() in ('unconfigured', 'inactive', 'active', 'finalized')
        if live.current() == 'finalized':
            assert live.node.finished.done()
            live.fresh()
    assert live.current() in ('unconfigured', 'inactive', 'active')
