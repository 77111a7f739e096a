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

:class:`ConfiguredLifecycleNode` adds the transitions every node with one
``configure`` step and one ``release`` step writes the same way: a failed
configure releases what it built and leaves the node up and unconfigured;
shutdown and error release from any state.
"""

import threading

from lifecycle_msgs.msg import Transition
from rclpy._rclpy_pybind11 import RCLError
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.task import Future
from skobj_ros.core.lifecycle import resolve_request
from skobj_ros.nodes.runner import StartupError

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


class ConfiguredLifecycleNode(GuardedLifecycleNode):
    """
    Guarded lifecycle node built by ``configure()`` and freed by ``release()``.

    A subclass provides ``configure()`` (build everything from the
    parameters; raise to fail the transition) and ``release()`` (free it;
    safe to call twice and after a failed configure).
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        #: Done once the node has shut down (the lifecycle ``shutdown`` transition).
        self.finished = Future()
        #: Why the last configure failed (None after a success).
        self.configure_error = None
        self._quiet = False

    def autostart(self):
        """Configure and activate now; on failure destroy the node and raise StartupError."""
        self._quiet = True  # the caller reports a failure (main: one line, exit 2)
        try:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise self.configure_error
            if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
                raise StartupError('activation failed')
        except BaseException:
            self.destroy_node()
            raise
        finally:
            self._quiet = False

    def on_configure(self, state):
        """Run ``configure``; on failure release what it built and stay unconfigured."""
        self.configure_error = None
        try:
            self.configure()
        except Exception as exc:  # noqa: BLE001 - the transition fails, the node stays up
            self.release()
            self.configure_error = exc
            if not self._quiet:
                self.get_logger().error(f'configure failed: {exc}')
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        """Stop everything, from any state; ``finished`` completes."""
        self.release()
        if not self.finished.done():
            self.finished.set_result(True)
        return super().on_shutdown(state)

    def on_error(self, state):
        """Drop what a failed transition left; back to unconfigured."""
        self.release()
        return super().on_error(state)
