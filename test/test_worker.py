"""The inference thread: a process that exits with a window in flight ends cleanly."""

import subprocess
import sys
import textwrap

#: A child that exits while its inference thread runs torch ops for ``%s`` seconds (a window at
#: SIGINT on a loaded CPU); ``%s`` is what the main thread does before it exits.
CHILD = textwrap.dedent("""
    import threading
    import time
    import torch
    from skobj_ros.core.worker import InferenceWorker
    running, release = threading.Event(), threading.Event()
    def window(snap):
        running.set()
        x, t = torch.ones(128, 128), time.monotonic()
        while time.monotonic() - t < %s and not release.is_set():
            x = torch.tanh(x @ x)
    worker = InferenceWorker(window)
    worker.submit('snap')
    running.wait()
    %s
    print('exiting', flush=True)
""")


def run_child(seconds, before_exit='pass'):
    out = subprocess.run([sys.executable, '-c', CHILD % (seconds, before_exit)],
                         capture_output=True, text=True, timeout=60)
    return out.returncode, out.stdout + out.stderr


def test_exit_with_a_window_in_flight_waits_for_it_instead_of_aborting():
    # Without the wait the interpreter exits under the running torch op: abort
    # ("terminate called without an active exception", SIGABRT) or SIGSEGV.
    rc, out = run_child(1.0)
    assert rc == 0 and 'exiting' in out and 'terminate' not in out, (rc, out)


def test_stop_says_whether_the_thread_ended():
    stops = "print('stopped', worker.stop(0.01), release.set() or worker.stop(30), flush=True)"
    rc, out = run_child(30, stops)
    assert rc == 0 and 'stopped False True' in out, (rc, out)
