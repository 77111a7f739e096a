"""Cameras and the detector model: projection, keypoint noise, object detections."""

import numpy as np
from skobj_ros.datasets.synth.common import (CONFUSABLE, JOINT_MISS, JOINT_SCORE, randomization,
                                             runs, smooth_noise, VIEWS)
from skobj_ros.layout import IKEA_OBJECT_CLASSES


# cameras

def sample_camera(rng, view, img_shape, randomize=None):
    h, w = img_shape
    r = randomization(randomize)
    if view == 'around':  # anywhere around the bench, from near the floor to nearly overhead
        beta, elev = rng.uniform(-np.pi, np.pi), rng.uniform(0.05, 1.3)
    elif view == 'front':
        beta, elev = np.pi + rng.uniform(-0.6, 0.6), rng.uniform(0.1, 0.4)
    elif view == 'side':
        beta = (np.pi / 2 if rng.random() < 0.5 else -np.pi / 2) + rng.uniform(-0.45, 0.45)
        elev = rng.uniform(0.1, 0.4)
    elif view == 'top':
        beta, elev = np.pi + rng.uniform(-1.0, 1.0), rng.uniform(0.8, 1.2)
    else:
        raise ValueError(f"view must be one of {VIEWS} or 'around', got {view!r}")
    return {
        'view': view, 'beta': float(beta), 'elev': float(elev),
        'scale': float(rng.uniform(*r.camera_scale) * w / 1920.0),
        'dist': float(rng.uniform(*r.camera_dist)),
        'center': (float(rng.uniform(0.38, 0.62) * w), float(rng.uniform(0.42, 0.56) * h)),
        'ref': np.array([0.0, 0.35, 0.75]),
    }


def project(p, cam):
    """Project local 3D points ``[..., 3]`` (meters) to pixels ``[..., 2]``."""
    q = p - cam['ref']
    cb, sb = np.cos(cam['beta']), np.sin(cam['beta'])
    x = cb * q[..., 0] - sb * q[..., 1]
    y = sb * q[..., 0] + cb * q[..., 1]
    ce, se = np.cos(cam['elev']), np.sin(cam['elev'])
    up = y * se + q[..., 2] * ce
    depth = y * ce - q[..., 2] * se
    f = cam['scale'] * cam['dist'] / np.maximum(cam['dist'] + depth, 0.5)
    return np.stack([cam['center'][0] + f * x, cam['center'][1] - f * up], -1)


# detector noise

def keypoint_noise(kp, rng, img_shape, randomize=None):
    """
    Turn clean projected joints ``[M, T, V, 2]`` into pose-estimator output.

    ``randomize`` sets the noise and miss ranges and the share of persons
    seen by an always-17 estimator (``perturb``'s ``low-joints`` style).
    """
    r = randomization(randomize)
    m, n, v, _ = kp.shape
    h, w = img_shape
    span = np.maximum(kp[..., 1].max(axis=(1, 2)) - kp[..., 1].min(axis=(1, 2)), 50.0)
    sigma = (span * rng.uniform(*r.pose_noise, size=m))[:, None, None, None]
    xy = kp + rng.normal(size=kp.shape) * sigma
    outlier = rng.random((m, n, v)) < 0.004
    xy += outlier[..., None] * rng.normal(size=kp.shape) * 8.0 * sigma
    score = (JOINT_SCORE + rng.uniform(-0.12, 0.05, size=(m, 1, 1))
             + rng.normal(0.0, 0.08, size=(m, n, v)))
    score = np.clip(score, 0.05, 0.99)
    run = int(rng.integers(1, 5))
    rate = np.minimum(JOINT_MISS * rng.uniform(*r.joint_miss, size=(m, 1, 1)), 0.5)
    start = rng.random((m, v, n)) < rate.transpose(0, 2, 1) / run
    miss = runs(start, run).transpose(0, 2, 1)
    miss |= (rng.random((m, n)) < 0.01)[..., None]
    inside = (xy[..., 0] >= 0) & (xy[..., 0] < w) & (xy[..., 1] >= 0) & (xy[..., 1] < h)
    score = np.where(inside, score, 0.3 * score)
    xy = np.clip(xy, 0.0, [w - 1.0, h - 1.0])
    score[miss] = 0.0
    xy[miss] = 0.0
    if r.always17:
        from skobj_ros.encoding.shifts import LowJoints
        style = np.flatnonzero(rng.random(m) < r.always17)
        if len(style):
            clip = LowJoints(rng.uniform(0.0, 0.1))(
                {'keypoint': xy[style], 'keypoint_score': score[style], 'img_shape': (h, w),
                 'total_frames': n}, rng)
            xy[style], score[style] = clip['keypoint'], clip['keypoint_score']
    return xy.astype(np.float32), score.astype(np.float32)


def detect(xy, cls, held, rng, img_shape, fps):
    """
    Turn clean part centers ``[N, T, 2]`` into instance-segmenter output.

    Returns the padded ``[T, K]`` arrays and, per slot, whether it is a false
    positive and which instance it shows (-1 for none).
    """
    n_inst, n = xy.shape[0], xy.shape[1]
    h, w = img_shape
    cls = np.asarray(cls, dtype=np.int64)
    inside = (xy[..., 0] >= 0) & (xy[..., 0] < w) & (xy[..., 1] >= 0) & (xy[..., 1] < h)
    # true positives: missed often while held, centers shifted by the occluding hand
    p_static, p_held = rng.uniform(0.02, 0.08), rng.uniform(0.25, 0.55)
    run_h = int(rng.integers(3, 9))
    miss_s = runs(rng.random((n_inst, n)) < p_static / 2, 2)
    miss_h = runs(rng.random((n_inst, n)) < p_held / run_h, run_h)
    det = inside & ~np.where(held, miss_h, miss_s)
    sigma = rng.uniform(1.5, 5.0) * np.where(held, 3.0, 1.0)[..., None]
    shift = smooth_noise(rng, n, 2 * n_inst, fps, 0.5, 12.0)
    shift = shift.reshape(n, n_inst, 2).transpose(1, 0, 2)
    txy = xy + rng.normal(size=xy.shape) * sigma + shift * held[..., None]
    ts = 1.0 - rng.beta(1.3, 9.0, size=(n_inst, 1)) + rng.normal(0.0, 0.03, size=(n_inst, n))
    ts = np.where(held, ts * rng.uniform(0.45, 0.9, size=(n_inst, n)), ts)
    ts = np.clip(ts, 0.12, 0.995)
    # class confusions: a second, weak mask of a similar board on the same part
    confused = rng.random(n_inst) < 0.12
    alt = np.array([rng.choice(CONFUSABLE[c]) for c in cls], dtype=np.int64)
    rate = rng.uniform(0.2, 0.6, (n_inst, 1))
    c_on = det & confused[:, None] & (rng.random((n_inst, n)) < rate)
    cxy = txy + rng.normal(size=xy.shape) * 6.0
    cs = rng.uniform(0.1, 0.5, size=(n_inst, n))
    # persistent phantoms and one-frame blips
    k = int(rng.poisson(1.2))
    s_xy = np.stack([rng.uniform(0, w, k), rng.uniform(0.3 * h, h, k)], -1)[:, None]
    s_xy = s_xy + rng.normal(size=(k, n, 2)) * 4.0
    s_cls = rng.integers(0, len(IKEA_OBJECT_CLASSES), k)
    s_on = rng.random((k, n)) < rng.uniform(0.05, 0.5, (k, 1))
    s_s = rng.uniform(0.1, 0.5, (k, n))
    b_xy = np.stack([rng.uniform(0, w, (3, n)), rng.uniform(0, h, (3, n))], -1)
    b_cls = rng.integers(0, len(IKEA_OBJECT_CLASSES), 3)
    b_on = rng.random((3, n)) < 0.05
    b_s = rng.uniform(0.1, 0.5, (3, n))
    all_xy = np.concatenate([txy, cxy, s_xy, b_xy], 0)
    all_s = np.concatenate([ts, cs, s_s, b_s], 0)
    on = np.concatenate([det, c_on, s_on, b_on], 0)
    all_c = np.concatenate([cls, alt, s_cls, b_cls])
    fp = np.concatenate([np.zeros(n_inst, bool), np.ones(n_inst + k + 3, bool)])
    inst = np.concatenate([np.arange(n_inst), np.arange(n_inst), np.full(k + 3, -1)])
    # per frame: sort by score, pad
    order = np.argsort(np.where(on, -all_s, np.inf), axis=0, kind='stable')
    kmax = int(on.sum(0).max()) if on.size else 0
    order = order[:kmax].T  # [T, K]
    on_k = np.take_along_axis(on.T, order, 1)
    out_xy = np.clip(all_xy.transpose(1, 0, 2)[np.arange(n)[:, None], order], 0.0,
                     [w - 1.0, h - 1.0])
    out_s = np.take_along_axis(all_s.T, order, 1)
    out_c = all_c[order]
    return {
        'object_xy': np.where(on_k[..., None], out_xy, 0.0).astype(np.float32),
        'object_score': np.where(on_k, out_s, 0.0).astype(np.float32),
        'object_class': np.where(on_k, out_c, -1).astype(np.int64),
        'is_fp': on_k & fp[order],
        'instance': np.where(on_k, inst[order], -1),
    }
