"""
The per-point heatmap reference: one Gaussian at a time, PYSKL's ``generate_a_heatmap`` rule.

A window ``[int(mu - 3 sigma), int(mu + 3 sigma)]`` per point, merged by
maximum, joints and object centers alike, the way PYSKL's pipeline spends
its time.  The tests check the vectorized encoder against it (to 1e-6)
and the bench times the encoder against it; it is never on a live path.
"""

from typing import Any, Dict

import numpy as np

from skobj_ros.encoding.heatmaps import HEATMAP_EPS


def draw_gaussian(out: Any, mu_x: Any, mu_y: Any, value: Any, sigma: float,
                  eps: float = HEATMAP_EPS) -> None:
    """Merge one Gaussian of peak ``value`` at ``(mu_x, mu_y)`` into ``out [H, W]`` by maximum."""
    if not value >= eps:
        return
    height, width = out.shape
    st_x, ed_x = max(int(mu_x - 3 * sigma), 0), min(int(mu_x + 3 * sigma) + 1, width)
    st_y, ed_y = max(int(mu_y - 3 * sigma), 0), min(int(mu_y + 3 * sigma) + 1, height)
    if st_x >= ed_x or st_y >= ed_y:
        return
    x = np.arange(st_x, ed_x, dtype=np.float64)
    y = np.arange(st_y, ed_y, dtype=np.float64)[:, None]
    patch = np.exp(-((x - mu_x) ** 2 + (y - mu_y) ** 2) / (2 * sigma ** 2)) * value
    out[st_y:ed_y, st_x:ed_x] = np.maximum(out[st_y:ed_y, st_x:ed_x], patch)


def reference_joint_heatmaps(kp: np.ndarray, score: Any, shape: Any, sigma: float = 0.6,
                             eps: float = HEATMAP_EPS) -> Any:
    """Return ``[T, V, H, W]`` for ``kp [M, T, V, 2]``, as :func:`gaussian_heatmaps` does."""
    num_persons, frames, joints, _ = kp.shape
    out = np.zeros((frames, joints) + tuple(shape), np.float32)
    for t in range(frames):
        for v in range(joints):
            for m in range(num_persons):
                draw_gaussian(out[t, v], float(kp[m, t, v, 0]), float(kp[m, t, v, 1]),
                              float(score[m, t, v]), sigma, eps)
    return out


def reference_heatmaps(clip: Dict[str, Any], shape: Any, num_joints: int, num_classes: int,
                       sigma: float = 0.6, eps: float = HEATMAP_EPS) -> Any:
    """Return ``[C, T, H, W]`` of a clip (joints, then one channel per object class)."""
    kp, score = clip['keypoint'], clip['keypoint_score']
    xy, obj_score, obj_class = clip['object_xy'], clip['object_score'], clip['object_class']
    frames = int(clip['total_frames'])
    out = np.zeros((num_joints + num_classes, frames) + tuple(shape), np.float32)
    for t in range(frames):
        for v in range(num_joints):
            for m in range(kp.shape[0]):
                draw_gaussian(out[v, t], float(kp[m, t, v, 0]), float(kp[m, t, v, 1]),
                              float(score[m, t, v]), sigma, eps)
        for k in range(xy.shape[1]):
            if obj_class[t, k] >= 0:
                draw_gaussian(out[num_joints + int(obj_class[t, k]), t], float(xy[t, k, 0]),
                              float(xy[t, k, 1]), float(obj_score[t, k]), sigma, eps)
    return out
