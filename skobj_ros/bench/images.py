"""
Image work per message: ``mask_centers_ms`` and ``debug_image_ms`` (OpenCV, one core).

``mask_centers_ms`` is the issue's figure: a 1920x1080 class map with 7
classes and 10 instances (ellipses of about 160 x 80 pixels, random places
and angles), decoded from a sensor_msgs/Image-like message and reduced to
centers, with OpenCV on one thread (and torch's threads, though unused, set
to one). The goal is at most 5 ms so a 30 Hz segmenter never queues; it is
judged on the thread's CPU time (``mask_centers_cpu_ms``: the cost on one
core, whatever else the machine runs), wall time is reported beside it. The
class + instance map of the same scene and the same with a score image are
reported beside it. ``debug_image_ms`` times the recognizer's debug picture
of one paper-size window (24 x 48 x 56 x 56).
"""

import time
from types import SimpleNamespace

import numpy as np

#: The goal of ``mask_centers_ms`` (ms per 1920x1080 mask, one core).
MASK_CENTERS_GOAL_MS = 5.0


def _timed(fn, runs):
    """
    Return (median wall ms, best wall ms, median CPU ms of this thread) of ``fn()``.

    The thread's CPU time is the cost on one core whatever else the machine
    runs; wall time on a shared machine also holds the waits for a core.
    """
    fn()
    wall, cpu = [], []
    for _ in range(runs):
        c0, t0 = time.thread_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return (1e3 * float(np.median(wall)), 1e3 * float(np.min(wall)),
            1e3 * float(np.median(cpu)))


def mask_scene(seed=0, size=(1920, 1080), classes=7, instances=10):
    """Return (class map, class + instance map, score image) of the benchmark scene."""
    import cv2
    rng = np.random.default_rng(seed)
    w, h = size
    cls = np.zeros((h, w), np.uint8)
    inst = np.zeros((h, w, 2), np.uint8)
    score = np.zeros((h, w), np.float32)
    for i in range(instances):
        c = i % classes + 1
        center = (int(rng.integers(100, w - 100)), int(rng.integers(100, h - 100)))
        angle = float(rng.uniform(0, 180))
        cv2.ellipse(cls, center, (80, 40), angle, 0, 360, c, -1)
        cv2.ellipse(inst, center, (80, 40), angle, 0, 360, (c, i + 1), -1)
        cv2.ellipse(score, center, (80, 40), angle, 0, 360, float(rng.uniform(0.3, 1.0)), -1)
    return cls, inst, score


def _message(pixels, encoding):
    return SimpleNamespace(height=pixels.shape[0], width=pixels.shape[1], encoding=encoding,
                           is_bigendian=False, step=pixels.strides[0], data=pixels.tobytes())


def bench_images(runs=200):
    """Return the image keys (ms, median and best of ``runs``) measured on one thread."""
    import cv2
    import torch
    from skobj_ros.core.debug_image import window_image
    from skobj_ros.core.masks import find_instances, MaskSettings
    from skobj_ros.messages.images import decode_image
    # No retain_freed_memory() here (mask_centers' main calls it): it would change how every
    # later section of this process allocates, eager baselines included.
    threads = cv2.getNumThreads(), torch.get_num_threads()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    try:
        cls, inst, score = mask_scene()
        settings = MaskSettings()
        msgs = {'class': _message(cls, 'mono8'), 'instance': _message(inst, '8UC2')}
        found = find_instances(decode_image(msgs['class']), settings)
        if len(found) != 10:
            raise RuntimeError(f'benchmark scene gave {len(found)} instances, not 10')
        out = {}
        for key, fn in (
                ('mask_centers', lambda: find_instances(decode_image(msgs['class']), settings)),
                ('mask_centers_instance_map',
                 lambda: find_instances(decode_image(msgs['instance']), settings)),
                ('mask_centers_with_scores',
                 lambda: find_instances(decode_image(msgs['class']), settings, score))):
            out[f'{key}_ms'], out[f'{key}_best_ms'], out[f'{key}_cpu_ms'] = _timed(fn, runs)
        rng = np.random.default_rng(0)
        imgs = rng.random((24, 48, 56, 56), dtype=np.float32) ** 8
        top = [('pick up leg', 0.7), ('spin leg', 0.2), ('NA', 0.1)]
        out['debug_image_ms'], out['debug_image_best_ms'], out['debug_image_cpu_ms'] = _timed(
            lambda: window_image(imgs, 'both', top, frames=50), max(20, runs // 4))
        out['image_threads'] = 1
        return out
    finally:
        cv2.setNumThreads(threads[0])
        torch.set_num_threads(threads[1])
