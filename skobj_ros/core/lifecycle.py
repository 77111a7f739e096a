"""
Which ``change_state`` request a lifecycle node may act on, and the line it logs when not.

The rules of rclcpp's lifecycle nodes, written once without ROS: a request
names a transition by label (which wins when given, as in rclcpp) or by id;
it is carried out only when it is one of the transitions the current
primary state offers. Anything else, any id 0-255, an unknown label, a
request while a transition is running, is answered ``success: false`` with
one log line and changes nothing. rclpy 7.1 (Jazzy) instead lets rcl raise
``Transition is not registered`` out of the service callback, which ends
the process (ros2/rclpy#1209, fixed upstream after the Jazzy wheels):
:class:`skobj_ros.nodes.lifecycle.GuardedLifecycleNode` checks here first.
"""

from typing import Any, Tuple

#: The states a node rests in; in any other (configuring, ...) a transition is running.
PRIMARY_STATES = ('unconfigured', 'inactive', 'active', 'finalized')


def resolve_request(state: Any, available: Any, transition_id: int = 0, label: str = '',
                    busy: bool = False) -> Tuple[Any, Any]:
    """
    Return ``(transition id, None)`` if the request is valid in ``state``, else ``(None, why)``.

    ``available`` is ``[(id, label), ...]``: the transitions ``state``
    offers (rcl's ``available_transitions``). ``why`` is the one line the
    node logs; it names the request, the state and what is valid there.
    ``busy``: another request's transition is running (its callbacks may
    not have moved the state machine yet).
    """
    asked = f'label {label!r}' if label else f'id {transition_id}'
    if busy or state not in PRIMARY_STATES:
        return None, (f'change_state {asked} rejected: a transition is running (state '
                      f'{state!r}); state unchanged, ask again when it is done')
    for tid, tlabel in available:
        if (tlabel == label) if label else (tid == transition_id):
            return tid, None
    valid = ', '.join(f'{tlabel} ({tid})' for tid, tlabel in available) or 'none'
    return None, (f'change_state {asked} rejected: not a transition of state {state!r} '
                  f'(valid there: {valid}); state unchanged')
