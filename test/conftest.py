"""
Test-session isolation: DDS on localhost only, a private domain, logs in a temp dir.

Set before anything imports rclpy, so every context this session creates and
every child process it starts inherits them.
"""

import faulthandler
import os
import tempfile

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)
# Under pytest-xdist (make test: `-n 2`) each worker takes the domain after the controller's,
# which it inherited: workers of one run never share a domain (nor its traffic or teardown hangs).
_worker = os.environ.get('PYTEST_XDIST_WORKER', '')
if _worker.startswith('gw') and os.environ.get('ROS_DOMAIN_ID', '').isdigit():
    _base = int(os.environ['ROS_DOMAIN_ID']) - 5
    os.environ['ROS_DOMAIN_ID'] = str(5 + (_base + 1 + int(_worker[2:])) % 90)
else:
    os.environ['ROS_DOMAIN_ID'] = str(5 + os.getpid() % 90)
os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='skobj_ros_test_log_')
# Nodes built with backend auto skip timing the peer engines (seconds per start); the tests
# of the timing turn it back on (test/test_peers.py).
os.environ['SKOBJ_ROS_AUTO_PEERS'] = '0'

# A Fast DDS participant teardown can hang holding the GIL (docs/architecture.md, "Tests"):
# dump the stacks and exit instead of hanging CI forever.
faulthandler.dump_traceback_later(float(os.environ.get('SKOBJ_TEST_HANG_S', '1380')), exit=True)


import pytest  # noqa: E402  (the environment above must be set first)


@pytest.fixture(scope='session')
def ros_context():
    """Return one rclpy context for the whole session, shut down at its end."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


@pytest.fixture(scope='session')
def small_checkpoint(tmp_path_factory):
    """Return a small random-weight checkpoint (fast to run) made by the package's own code."""
    from skobj_ros.networks.checkpoint import make_random_checkpoint
    path = tmp_path_factory.mktemp('ckpt') / 'random_small.safetensors'
    make_random_checkpoint(str(path), seed=0, class_names=[f'action {i}' for i in range(5)],
                           clip_len=16, heatmap_size=(32, 32), base_channels=8)
    return path


#: The longest files (up to a minute or two each on 2 busy cores), run first: under `-n 2 --dist
#: worksteal` (make test) an idle worker steals from the end of the other's queue, so the two
#: finish together rather than one waiting on a long test handed out last.
LONGEST_FIRST = ('test_your_own_cell.py', 'test_demo.py', 'test_distributed.py',
                 'test_reliability.py', 'test_flake8.py', 'test_replay.py', 'test_lifecycle.py',
                 'test_fuzz.py', 'test_peers.py')


def pytest_collection_modifyitems(items):
    """Put the longest files first; every other file keeps its place, every test its order."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
