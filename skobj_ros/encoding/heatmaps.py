"""
Keypoint and object heatmaps: one Gaussian per point, vectorized over points and frames.

:func:`gaussian_heatmaps` draws the points of one frame; the
:class:`GenerateHeatmaps` transform turns a clip into PoseConv3D's input
volume ``[C, T, H, W]`` (joints, then one channel per object class, as
``modality`` picks).  The per-point reference it is tested against is
:mod:`.reference`.
"""

from typing import Any, Dict

import numpy as np
from skobj_ros.encoding.clips import (check_shape, clip_frames, clip_image_shape, clip_objects,
                                      clip_persons)
from skobj_ros.layout import IKEA_OBJECT_CLASSES, MODALITIES, NUM_JOINTS


#: Points whose score is below this are not drawn (PYSKL's EPS).
HEATMAP_EPS = 1e-3


def _splat(buf: Any, plane: Any, x: Any, y: Any, value: Any, height: int, width: int, sigma: float,
           eps: float) -> None:
    """
    Max-merge one truncated Gaussian per point into the flat ``[P*H*W]`` buffer.

    All points are handled at once: each gets a small window (the bounded
    support PYSKL's generate_a_heatmap uses), the separable Gaussian is
    evaluated on it and ``np.maximum.at`` merges overlapping windows of the
    same plane, which is what the per-point loop's ``np.maximum`` does.
    Window bounds are computed in float64 from the given coordinates, like
    PYSKL's ``int(mu_x - 3 * sigma)`` (``int`` truncates toward zero).
    """
    x = np.asarray(x, np.float64).ravel()
    y = np.asarray(y, np.float64).ravel()
    value = np.asarray(value, np.float64).ravel()
    plane = np.asarray(plane, np.intp).ravel()
    with np.errstate(invalid='ignore'):
        keep = (value >= eps) & np.isfinite(value) & np.isfinite(x) & np.isfinite(y)
    radius = 3.0 * sigma
    x0 = np.maximum(np.trunc(x - radius), 0.0)
    x1 = np.minimum(np.trunc(x + radius) + 1.0, float(width))
    y0 = np.maximum(np.trunc(y - radius), 0.0)
    y1 = np.minimum(np.trunc(y + radius) + 1.0, float(height))
    with np.errstate(invalid='ignore'):
        keep &= (x1 > x0) & (y1 > y0)
    if not keep.any():
        return
    x, y, value, plane = x[keep], y[keep], value[keep], plane[keep]
    x0, x1, y0, y1 = x0[keep], x1[keep], y0[keep], y1[keep]

    span = int(max((x1 - x0).max(), (y1 - y0).max()))
    steps = np.arange(span, dtype=np.float64)
    px = x0[:, None] + steps                                   # [N, S] pixel columns
    py = y0[:, None] + steps                                   # [N, S] pixel rows
    inside = (py < y1[:, None])[:, :, None] & (px < x1[:, None])[:, None, :]
    scale = -0.5 / (sigma * sigma)
    gx = np.exp(scale * (px - x[:, None]) ** 2)
    gy = np.exp(scale * (py - y[:, None]) ** 2) * value[:, None]
    patch = (gy[:, :, None] * gx[:, None, :]).astype(np.float32)
    flat = ((plane[:, None, None] * height + py.astype(np.intp)[:, :, None]) * width
            + px.astype(np.intp)[:, None, :])
    np.maximum.at(buf, flat[inside], patch[inside])


def _check_sigma(sigma: float) -> None:
    if not sigma > 0:
        raise ValueError(f'sigma must be positive, got {sigma!r}')


def gaussian_heatmaps(kp: np.ndarray, score: Any, shape: Any, sigma: float = 0.6,
                      eps: float = HEATMAP_EPS) -> Any:
    """
    Draw PoseConv3D joint heatmaps, ``[T, V, H, W]`` float32.

    ``kp`` is ``[M, T, V, 2]`` (x, y) on the heatmap's pixel grid, ``score``
    ``[M, T, V]``.  Each point with ``score >= eps`` becomes
    ``exp(-((x - mu_x)^2 + (y - mu_y)^2) / (2 sigma^2)) * score`` on the
    integer pixels of PYSKL's window ``[int(mu - 3 sigma), int(mu + 3 sigma)]``
    clipped to the canvas; persons of the same joint merge by maximum.  The
    peak is the score as given (not clipped), so callers decide what a
    confidence above one means.  Points with non-finite values are skipped.
    """
    _check_sigma(sigma)
    height, width = check_shape(shape)
    kp = np.asarray(kp)
    score = np.asarray(score)
    if kp.ndim != 4 or kp.shape[-1] != 2 or score.shape != kp.shape[:3]:
        raise ValueError(f'expected kp [M, T, V, 2] and score [M, T, V], got '
                         f'{kp.shape} and {score.shape}')
    _, frames, joints = score.shape
    buf = np.zeros(frames * joints * height * width, np.float32)
    plane = np.broadcast_to(np.arange(frames * joints).reshape(1, frames, joints), score.shape)
    _splat(buf, plane, kp[..., 0], kp[..., 1], score, height, width, sigma, eps)
    return buf.reshape(frames, joints, height, width)


class GenerateHeatmaps:
    """
    Render the clip into the network input ``clip['imgs']``, ``[C, T, H, W]`` float32.

    Channels are the ``num_joints`` joint heatmaps (modality ``'skeleton'``
    or ``'both'``) followed by one heatmap per object class (``'objects'``
    or ``'both'``); ``H, W`` is ``img_shape``.  Object centers are drawn
    exactly like joints (:func:`gaussian_heatmaps`' rule), every instance
    into its class's channel with its score as peak, so several instances of
    a class merge by maximum.  Instances with class -1 are padding.  A clip
    without persons gives all-zero joint channels, one without objects
    all-zero object channels.
    """

    def __init__(self, sigma: float = 0.6, num_joints: int = NUM_JOINTS,
                 num_object_classes: int = len(IKEA_OBJECT_CLASSES),
                 modality: str = 'both') -> None:
        if modality not in MODALITIES:
            raise ValueError(f'modality must be one of {MODALITIES}, got {modality!r}')
        _check_sigma(sigma)
        self.sigma = float(sigma)
        self.num_joints = int(num_joints)
        self.num_object_classes = int(num_object_classes)
        self.modality = modality

    def __call__(self, clip: Dict[str, Any]) -> Any:
        height, width = clip_image_shape(clip)
        frames = clip_frames(clip)
        planes, xs, ys, values = [], [], [], []
        channels = 0
        if self.modality in ('skeleton', 'both'):
            kp, score = clip_persons(clip, self.num_joints)
            if kp.shape[2] != self.num_joints:
                raise ValueError(f'clip has {kp.shape[2]} joints, expected {self.num_joints}')
            # plane (joint v, frame t) = v * T + t: the [C, T] layout, no transpose needed.
            plane = np.arange(self.num_joints)[None, None, :] * frames + \
                np.arange(frames)[None, :, None]
            planes.append(np.broadcast_to(plane, score.shape).ravel())
            xs.append(kp[..., 0].ravel())
            ys.append(kp[..., 1].ravel())
            values.append(score.ravel())
            channels += self.num_joints
        if self.modality in ('objects', 'both'):
            xy, score, cls = clip_objects(clip)
            if cls.size and cls.max() >= self.num_object_classes:
                raise ValueError(f'object class {int(cls.max())} outside the '
                                 f'{self.num_object_classes} object channels')
            real = cls >= 0
            frame = np.broadcast_to(np.arange(frames)[:, None], cls.shape)
            planes.append((channels + cls[real]) * frames + frame[real])
            xs.append(xy[..., 0][real])
            ys.append(xy[..., 1][real])
            values.append(score[real])
            channels += self.num_object_classes
        buf = np.zeros(channels * frames * height * width, np.float32)
        if planes:
            _splat(buf, np.concatenate(planes), np.concatenate(xs), np.concatenate(ys),
                   np.concatenate(values), height, width, self.sigma, HEATMAP_EPS)
        out = dict(clip)
        out['imgs'] = buf.reshape(channels, frames, height, width)
        return out
