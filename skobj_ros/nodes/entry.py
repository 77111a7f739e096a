"""
The nodes' process entry points, light enough to refuse a bad start in a fraction of a second.

``python -m skobj_ros recognizer`` (and ``ros2 run skobj_ros recognizer``)
come here first: the command line's parameter overrides are checked against
the node's table (:func:`skobj_ros.core.rosargs.preflight`, no rclpy, no
torch); only then are rclpy, the node module and torch behind it imported.
A bad value or model file is thus one line and exit 2 in well under a
second of work, instead of after 5-10 s of imports.
"""

import importlib
import sys

from skobj_ros.core.memory import retain_freed_memory
from skobj_ros.core.params import MASK_CENTERS_PARAMS, PARAMS
from skobj_ros.core.rosargs import preflight


def _refused(prog, table, args):
    """Print the one line and return 2 if the command line cannot start ``prog``, else None."""
    reason = preflight(sys.argv if args is None else args, prog, table)
    if reason:
        print(f'{prog}: cannot start: {reason}', file=sys.stderr)
        return 2
    return None


def _node_class(module, name):
    """
    Import the node's module, then set the process's malloc up; return the node class.

    The malloc settings come after the heavy imports, as they did when the
    node modules ran them from ``main``: made before torch is imported
    they left the recognizer's object subscription without messages in
    test_node_process (measured; not understood further).
    """
    cls = getattr(importlib.import_module(module), name)
    retain_freed_memory()  # this process is the node's own (see the function)
    return cls


def recognizer(args=None):
    """Run the recognizer until Ctrl-C / SIGTERM / shutdown; exit 2 and one line on a bad start."""
    refused = _refused('recognizer', PARAMS, args)
    if refused:
        return refused
    from skobj_ros.nodes.runner import run_node
    return run_node(
        'recognizer', lambda: _node_class('skobj_ros.nodes.recognizer_node', 'RecognizerNode')(),
        args)


def mask_centers(args=None):
    """Run mask_centers until Ctrl-C / SIGTERM; exit 2 with one line on a bad start."""
    refused = _refused('mask_centers', MASK_CENTERS_PARAMS, args)
    if refused:
        return refused
    from skobj_ros.nodes.runner import run_node

    def make_node():
        import cv2
        cv2.setNumThreads(1)  # per-mask work is small: threads cost more than they bring here
        return _node_class('skobj_ros.nodes.mask_centers_node', 'MaskCentersNode')()
    return run_node('mask_centers', make_node, args)


if __name__ == '__main__':
    sys.exit(recognizer())
