"""docs/anticipation.md's rclpy client: one "fetch the part" event per action, over DDS."""

import json
import os
from pathlib import Path
import re
import select
import signal
import subprocess
import sys
import time

import pytest
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosharness import SpinThread, wait_until
from std_msgs.msg import String

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent


def docs_client(topic):
    """Return the Python client of docs/anticipation.md, listening on ``topic``."""
    text = (ROOT / 'docs' / 'anticipation.md').read_text()
    code = re.search(r'```python\n(.*?)```', text, re.S).group(1)
    assert "'action_result'" in code
    return code.replace("'action_result'", repr(topic))


def result(stamp, label, started, upcoming, next_in_s):
    """Return an action_result's JSON with the keys the client reads (README's contract)."""
    return json.dumps({'schema': 'skobj_ros/action_result/2', 'stamp': stamp,
                       'smoothed_label': label, 'action_started': started,
                       'next_actions': [{'label': n, 'probability': 0.8} for n in upcoming],
                       'next_in_s': next_in_s,
                       'next_source': 'task_model' if upcoming else 'none'})


def read_lines(proc, want, timeout=30.0):
    """
    Return the stdout lines of ``proc`` once ``want`` of them came (or the timeout passed).

    Reads the pipe's file descriptor itself (``os.read``), never the text
    wrapper: two lines arriving in one chunk would leave the second in the
    wrapper's buffer, which ``select`` does not see and ``communicate`` (reading
    the descriptor) never returns. A part line waits in ``proc.partial``.
    """
    lines, deadline = [], time.monotonic() + timeout
    fd = proc.stdout.fileno()
    while len(lines) < want and time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.1)
        if not ready:
            continue
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        text = getattr(proc, 'partial', '') + chunk.decode()
        *done, proc.partial = text.split('\n')
        lines += [line.strip() for line in done]
    return lines


def test_the_docs_client_raises_one_fetch_event_per_action(ros_context):
    import rclpy
    node = rclpy.create_node('anticipation_feed', context=ros_context)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(String, '/fetch_test/action_result', qos)
    spin = SpinThread(node)
    proc = subprocess.Popen([sys.executable, '-c', docs_client('/fetch_test/action_result')],
                            cwd=ROOT, env=dict(os.environ), stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # "pick up leg" counts down from 2.0 s, then "align" (next: spin) from 3.0 s; a window
    # without a task model says nothing
    feed = [result(10 + 0.25 * i, 'pick up leg', 10.0, ['align'], 2.0 - 0.25 * i)
            for i in range(8)]
    feed.append(result(12.25, 'align', 12.25, [], None))
    feed += [result(12.5 + 0.25 * i, 'align', 12.25, ['spin', 'NA'], 3.0 - 0.25 * i)
             for i in range(12)]
    lines = []
    try:
        assert wait_until(lambda: pub.get_subscription_count() == 1, timeout=30)
        # The whole feed again until the events come: a message sent while the client's side
        # of the match was not yet up is lost, and a repeat must raise no second event.
        for _ in range(10):
            for data in feed:
                pub.publish(String(data=data))
            lines += read_lines(proc, 2 - len(lines), timeout=2.0)
            if len(lines) >= 2:
                break
        for data in feed:  # once more after both: still two events
            pub.publish(String(data=data))
        lines += read_lines(proc, 1, timeout=1.0)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        out = getattr(proc, 'partial', '') + out
        lines += [line.strip() for line in out.splitlines()]  # nothing more came
        spin.stop()
        node.destroy_node()
    assert lines == ['fetch the part for align (pick up leg ends in 1.50 s)',
                     'fetch the part for spin (align ends in 1.50 s)'], err
    assert proc.returncode == 0, err
