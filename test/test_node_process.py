"""`python -m skobj_ros recognizer` as its own OS process, talked to over DDS."""

import os
from pathlib import Path
import pickle
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from rosharness import (objects_msg, RELIABLE, ResultCollector, skeleton_msg, SpinThread,
                        wait_until)
from sensor_msgs.msg import PointCloud2

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent


def start(*ros_args):
    """
    Start the recognizer process with ``--ros-args ros_args`` (same DDS domain as tests).

    A crash of the child (one SIGSEGV at SIGINT was seen once in CI, never
    reproduced) prints every thread's stack to the stderr the tests show.
    """
    cmd = [sys.executable, '-m', 'skobj_ros', 'recognizer', '--ros-args', *ros_args]
    env = dict(os.environ, PYTHONFAULTHANDLER='1')
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_process_recognizes_over_dds_and_stops_cleanly_on_sigint(ros_context,
                                                                 small_checkpoint):
    # window_sec:=1, an integer for a DOUBLE: taken as 1.0 (rcl alone would refuse the start)
    proc = start('-r', '__ns:=/proc_test', '-p', f'model_path:={small_checkpoint}',
                 '-p', 'stride_sec:=0.2', '-p', 'window_sec:=1', '-p', 'min_frames:=5')
    client = rclpy.create_node('proc_client', namespace='proc_test', context=ros_context)
    pub_sk = client.create_publisher(PointCloud2, 'skeletons', RELIABLE)
    pub_obj = client.create_publisher(PointCloud2, 'objects', RELIABLE)
    results = ResultCollector(client)
    spin = SpinThread(client)
    try:
        assert wait_until(lambda: pub_sk.get_subscription_count() == 1
                          and client.count_publishers('/proc_test/action_result') == 1,
                          timeout=60), proc.poll()
        rng = np.random.default_rng(0)
        t0 = time.time()
        for i in range(75):  # 2.5 s: windows from 0.9 s on (min_window_fill), every 0.2 s
            pub_sk.publish(skeleton_msg(t0 + i / 30, rng=rng))
            pub_obj.publish(objects_msg(t0 + i / 30, rng=rng))
            time.sleep(max(0.0, t0 + (i + 1) / 30 - time.time()))
        assert wait_until(lambda: len(results.results) >= 3, timeout=20)
        r = results.snapshot()[0]
        assert r['frames'] >= 5 and abs(sum(r['scores'].values()) - 1) < 1e-6
    finally:
        spin.stop()
        client.destroy_node()
        proc.send_signal(signal.SIGINT)
        t = time.monotonic()
        try:
            out, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        stopped_after = time.monotonic() - t
    assert proc.returncode == 0, err
    assert stopped_after < 5.0
    assert 'Traceback' not in err
    # The start-up line names the window and the topics as resolved (namespace, remaps).
    startup = next(line for line in err.splitlines() if ']: model ' in line)
    assert 'window 1.0 s every 0.2 s' in startup
    assert startup.endswith('; in /proc_test/skeletons, /proc_test/objects; out '
                            '/proc_test/action, /proc_test/action_result')


@pytest.mark.parametrize('case', ['missing', 'pickle', 'torch'])
def test_bad_model_file_refuses_to_start_with_one_line(tmp_path, case):
    path = tmp_path / 'model.safetensors'
    if case == 'pickle':
        path.write_bytes(pickle.dumps({'state_dict': [1, 2, 3]}))
    elif case == 'torch':
        path = tmp_path / 'model.pt'
        path.write_bytes(b'PK\x03\x04' + bytes(100))
    proc = start('-p', f'model_path:={path}')
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert 'Traceback' not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith('recognizer: cannot start:'), err
    assert str(path.name) in lines[0] or 'pickle' in lines[0].lower()
