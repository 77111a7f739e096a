"""
Shared helpers for tests that run real rclpy nodes.

One rclpy context per test session (creating and destroying contexts in a
domain while another process does the same can hang Fast DDS), executors
stopped with a flag + ``spin_once`` loop and joined before the context shuts
down (docs/architecture.md, "Tests").
"""

import json
import threading
import time

import numpy as np
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from skobj_ros.messages.clouds import objects_to_cloud, skeletons_to_cloud
from std_msgs.msg import String

RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE)


class SpinThread:
    """Spin an executor in a thread until stopped; joinable, never left running."""

    def __init__(self, *nodes):
        self.executor = SingleThreadedExecutor(context=nodes[0].context)
        for node in nodes:
            self.executor.add_node(node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def stop(self):
        """Stop spinning, join the thread, shut the executor down."""
        self._stop.set()
        self._thread.join(timeout=10)
        assert not self._thread.is_alive(), 'executor thread did not stop'
        self.executor.shutdown(timeout_sec=2.0)


def wait_until(predicate, timeout=10.0, period=0.01):
    """Poll ``predicate`` until true or ``timeout`` s; return its last value."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() > deadline:
            return value
        time.sleep(period)


class ResultCollector:
    """Subscribe to ``action_result`` (and ``action``) of a recognizer and keep what arrives."""

    def __init__(self, node, prefix=''):
        self.results = []
        self.labels = []
        self._lock = threading.Lock()
        self._subs = [
            node.create_subscription(String, prefix + 'action_result', self._on_result,
                                     RELIABLE),
            node.create_subscription(String, prefix + 'action', self._on_label, RELIABLE)]

    def matched(self):
        """Return whether both result topics have a publisher matched to us."""
        return all(sub.get_publisher_count() >= 1 for sub in self._subs)

    def _on_result(self, msg):
        with self._lock:
            self.results.append(json.loads(msg.data))

    def _on_label(self, msg):
        with self._lock:
            self.labels.append(msg.data)

    def snapshot(self):
        """Return a copy of the results received so far."""
        with self._lock:
            return list(self.results)


def person(center, scale=100.0, rng=None, jitter=0.0):
    """Return a plausible COCO-17 upright body ``[17, 2]`` around ``center``."""
    # Unit-height template: head at the top, ankles at the bottom (y grows downwards).
    template = np.array([
        [0.0, -0.45], [-0.03, -0.47], [0.03, -0.47], [-0.06, -0.45], [0.06, -0.45],
        [-0.12, -0.3], [0.12, -0.3], [-0.18, -0.12], [0.18, -0.12], [-0.2, 0.02],
        [0.2, 0.02], [-0.08, 0.05], [0.08, 0.05], [-0.08, 0.28], [0.08, 0.28],
        [-0.08, 0.5], [0.08, 0.5]], dtype=np.float32)
    kp = np.asarray(center, np.float32) + scale * 2 * template
    if rng is not None and jitter:
        kp = kp + rng.normal(0, jitter, kp.shape).astype(np.float32)
    return kp


def skeleton_msg(stamp, center=(900.0, 500.0), persons=1, rng=None):
    """Build a valid skeleton cloud with ``persons`` bodies side by side."""
    kps = np.stack([person((center[0] + 300 * i, center[1]), rng=rng, jitter=2.0)
                    for i in range(persons)])
    return skeletons_to_cloud(kps, np.full(kps.shape[:2], 0.9, np.float32), stamp)


def objects_msg(stamp, n=3, num_classes=7, rng=None):
    """Build a valid object cloud with ``n`` instances near the first person's hands."""
    rng = rng or np.random.default_rng(0)
    xy = rng.uniform((800, 450), (1000, 600), (n, 2)).astype(np.float32)
    scores = rng.uniform(0.2, 1.0, n).astype(np.float32)
    classes = rng.integers(0, num_classes, n)
    return objects_to_cloud(xy, scores, classes, stamp)
