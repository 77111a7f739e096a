"""
How a node process starts and stops, and drops bad input: once for the recognizer and mask_centers.

A user starting a node gets either a running node or one line and exit 2 (bad
``--ros-args``, a bad model or parameter), never a traceback; Ctrl-C or
SIGTERM at any moment, start-up included, ends the process quietly with 0.
The executor is made before the node: the node's last start-up line tells
users (and tests) that it is up, and a signal right after that line must not
land inside the executor's constructor. The cheap checks before all this
(and before rclpy is imported) are :mod:`skobj_ros.nodes.entry`'s.

Two nodes of one fully qualified name (two recognizers started alike) run
side by side without a word from ROS, and their topics, ``/diagnostics``
statuses and services mix: :func:`watch_name` warns once.
"""

import sys

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

#: Seconds between looks at the ROS graph for another node of the same full name.
NAME_CHECK_PERIOD_SEC = 1.0


class StartupError(RuntimeError):
    """The node cannot start (or configure); the message is one line for the user."""


def run_node(prog, make_node, args=None, startup_errors=(ValueError, StartupError)):
    """
    Build the node with ``make_node()`` and spin it; return the process exit code.

    ``make_node`` may import the node's heavy modules itself (see entry.py).

    A node with a ``finished`` future (the lifecycle recognizer: its shutdown
    transition completes it) is spun until that future is done, any other
    until the context shuts down.
    """
    try:
        rclpy.init(args=args)
    except RCLError as exc:  # malformed --ros-args: rcl's own message, without a traceback
        print(f'{prog}: cannot start: bad --ros-args: {str(exc).split(", at ")[0]}',
              file=sys.stderr)
        return 2
    executor = SingleThreadedExecutor()
    try:
        node = make_node()
    except startup_errors as exc:
        print(f'{prog}: cannot start: {exc}', file=sys.stderr)
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()  # Ctrl-C / SIGTERM while loading: stop quietly
        return 0
    except Exception:
        if rclpy.ok():
            raise  # a bug: keep the traceback
        # SIGINT/SIGTERM during start-up shut the context down under the constructor.
        return 0
    try:
        executor.add_node(node)
        finished = getattr(node, 'finished', None)
        if finished is None:
            executor.spin()
        else:
            executor.spin_until_future_complete(finished)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # SIGINT/SIGTERM shut the context down while the executor built its wait set: rcl
        # says "context is not valid" instead of rclpy's ExternalShutdownException.
        if rclpy.ok():
            raise
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def reject_input(node, topic, exc, reason=None):
    """
    Count one dropped input message on ``node.rejected`` and warn, throttled.

    The reason is the exception's own code (a CloudError's or an image
    error's ``reason``) unless given.
    """
    reason = reason or getattr(exc, 'reason', 'invalid')
    with node.lock:
        node.rejected[(topic, reason)] += 1
    log_rejected(node.get_logger(), topic, exc, reason)


def log_arrival(logger, kind, got):
    """Log what one input message did (an :class:`~skobj_ros.core.inputs.Arrival`)."""
    if not got.accepted:
        log_rejected(logger, kind, got.error, got.reason)
        return
    if got.reset == 'backwards':
        what = 'window' if kind == 'skeletons' else 'object buffer'
        logger.info(f'{kind} stamps went back by more than 1 s (bag loop or clock reset): '
                    f'{what} reset ({got.resets} so far)', throttle_duration_sec=1.0)
    elif got.reset:
        logger.debug(f'{kind} window reset ({got.reset})')
    if got.objects_back:
        logger.info('object stream is back: object channels restored')


def log_rejected(logger, topic, exc, reason):
    """
    Warn, throttled, that one ``topic`` message was dropped, with the exception's one line.

    'internal' means a bug met a message, which is logged as an error with
    the exception's repr.
    """
    if reason == 'internal':
        logger.error(f'{topic} message dropped on an internal error: {exc!r}',
                     throttle_duration_sec=5.0)
    else:
        logger.warning(f'rejected {topic} message: {exc}', throttle_duration_sec=5.0)


def duplicate_name_line(fqn, executable):
    """Return the warning that another node has the full name ``fqn``, with the fix."""
    base = fqn.rsplit('/', 1)[-1]
    return (f'another node is also named {fqn}: both answer its services and publish on the '
            'same topics and /diagnostics names; start one of them under another name, e.g. '
            f'{executable} --ros-args -r __node:={base}_2')


def watch_name(node, executable):
    """
    Warn once when the ROS graph shows another node with ``node``'s fully qualified name.

    Checked every :data:`NAME_CHECK_PERIOD_SEC` on the steady clock (discovery
    takes a moment, and the other node may start later) until it warns;
    ``executable`` is the command the fix names. Returns the timer.
    """
    me = (node.get_name(), node.get_namespace())

    def check():
        if [n for n in node.get_node_names_and_namespaces() if tuple(n) == me][1:]:
            timer.cancel()
            node.get_logger().warning(duplicate_name_line(node.get_fully_qualified_name(),
                                                          executable))
    timer = node.create_timer(NAME_CHECK_PERIOD_SEC, check,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
    return timer
