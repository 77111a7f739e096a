"""
Small timings that used to sit in tests: cloud parsing, synthetic generation, page faults.

Tests assert behaviour only; what a change may make slower is measured
here, in the same report as the rest of the bench.
"""

import subprocess
import sys
import time

import numpy as np

#: Run in a fresh process (malloc settings are process-wide): page faults of the median
#: window on a thread of its own, like the node's inference thread, with or without
#: :func:`skobj_ros.backends.retain_freed_memory`.
RETAIN_PROBE = """
import resource, sys, threading
import numpy as np
import torch
from skobj_ros.backends import make_backend, retain_freed_memory
from skobj_ros.networks.pc3d import PC3D
applied = retain_freed_memory() if sys.argv[1] == '1' else None
faults = []
def windows():
    torch.set_num_threads(1)
    shape = (24, 16, 56, 56)  # full-size frames: activations of several MB each
    backend = make_backend('fp32', PC3D(in_channels=24, num_classes=5), shape)
    window = np.zeros(shape, np.float32)
    window[:, :, 20:24, 20:24] = 1.0
    for _ in range(3):  # the heap grows to its steady size
        backend(window)
    for _ in range(7):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        backend(window)
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
thread = threading.Thread(target=windows)
thread.start()
thread.join()
print(applied, sorted(faults)[3])
"""


def cloud_parse_us(runs=50, calls=20):
    """Return the median microseconds to parse a 2-person skeleton cloud."""
    from skobj_ros.messages.clouds import skeletons_from_cloud, skeletons_to_cloud
    rng = np.random.default_rng(0)
    msg = skeletons_to_cloud(rng.uniform(0, 480, (2, 17, 2)), rng.uniform(0, 1, (2, 17)), 5.25)
    skeletons_from_cloud(msg, image_size=(640, 480))
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        for _ in range(calls):
            skeletons_from_cloud(msg, image_size=(640, 480))
        times.append((time.perf_counter() - t0) / calls)
    return 1e6 * float(np.median(times))


def synth_clips_per_s(clips=60, seed=9):
    """Return trimmed synthetic clips generated per second."""
    from skobj_ros.datasets import synth
    t0 = time.perf_counter()
    synth.generate_dataset(clips, 0, seed=seed)
    return clips / (time.perf_counter() - t0)


def window_page_faults():
    """Return the median window's page faults with default malloc and with retained memory."""
    out = {}
    for flag, key in (('0', 'page_faults_default'), ('1', 'page_faults_retained')):
        text = subprocess.run([sys.executable, '-c', RETAIN_PROBE, flag], capture_output=True,
                              text=True, timeout=300, check=True).stdout.split()
        out[key] = int(text[1])
    return out


def bench_micro():
    """Return the section's figures as a dict."""
    out = {'cloud_parse_us': round(cloud_parse_us(), 1),
           'synth_clips_per_s': round(synth_clips_per_s(), 1)}
    if sys.platform.startswith('linux'):
        out.update(window_page_faults())
    return out
