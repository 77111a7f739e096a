"""
A LifecycleNode whose ``change_state`` service answers every request and survives it.

rclpy's own service callback hands the requested id straight to rcl, and an
id the current state does not offer raises out of the executor: one wrong
request from any process on the domain ends the node (ros2/rclpy#1209).
:class:`GuardedLifecycleNode` replaces that callback with one that checks
the request first (:func:`skobj_ros.core.lifecycle.resolve_request`), answers
an invalid one with ``success: false`` and one WARN line, and runs a valid
one through rclpy's public ``trigger_*`` methods, so the transition
callbacks, managed entities and state notifications stay rclpy's.
"""

import threading

from lifecycle_msgs.msg import Transition
from rclpy._rclpy_pybind11 import RCLError
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from skobj_ros.core.lifecycle import resolve_request

_SHUTDOWNS = (Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
              Transition.TRANSITION_INACTIVE_SHUTDOWN, Transition.TRANSITION_ACTIVE_SHUTDOWN)


class GuardedLifecycleNode(LifecycleNode):
    """LifecycleNode whose change_state rejects what the state machine does not offer."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        #: Held while a requested transition runs: a second request is answered, not run.
        self._transition_lock = threading.Lock()
        self._service_change_state.callback = self.on_change_state_request
        self._triggers = {
            Transition.TRANSITION_CONFIGURE: self.trigger_configure,
            Transition.TRANSITION_CLEANUP: self.trigger_cleanup,
            Transition.TRANSITION_ACTIVATE: self.trigger_activate,
            Transition.TRANSITION_DEACTIVATE: self.trigger_deactivate,
            **{tid: self.trigger_shutdown for tid in _SHUTDOWNS}}

    def lifecycle_state(self):
        """Return the label of the current state (``unconfigured``, ``configuring``, ...)."""
        return self._state_machine.current_state[1]

    def on_change_state_request(self, request, response):
        """Serve ``change_state``: run a valid transition, answer anything else with false."""
        if not self._transition_lock.acquire(blocking=False):
            _, why = resolve_request(self.lifecycle_state(), (), request.transition.id,
                                     request.transition.label, busy=True)
            self.get_logger().warning(why)
            response.success = False
            return response
        try:
            response.success = self._change_state(request)
        finally:
            self._transition_lock.release()
        return response

    def _change_state(self, request):
        state = self.lifecycle_state()
        available = [(t[0], t[1]) for t in self._state_machine.available_transitions]
        tid, why = resolve_request(state, available, request.transition.id,
                                   request.transition.label)
        trigger = self._triggers.get(tid)
        if trigger is None:
            self.get_logger().warning(why or f'change_state id {tid}: not a request a client '
                                             'may make; state unchanged')
            return False
        try:
            return trigger() == TransitionCallbackReturn.SUCCESS
        except RCLError as exc:  # the state machine refused after all: answer, stay up
            self.get_logger().error(f'change_state id {tid} from {state!r} failed: '
                                    f'{str(exc).split(", at ")[0]}')
            return False
