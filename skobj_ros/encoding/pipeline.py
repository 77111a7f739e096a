"""
Turn a clip dict of skeletons and object centers into PoseConv3D heatmap volumes.

This is the only encoder of the package: the recognizer node, offline bag
inference and training all call it, so a model always sees the input it was
trained on.  The semantics follow PYSKL's PoseConv3D pipeline
(UniformSampleFrames -> PoseCompact -> Resize -> [RandomResizedCrop -> Resize
-> Flip] -> GeneratePoseTarget) extended by the paper's object channels: the
center of every object instance is drawn like a joint into one heatmap per
object class, with its confidence as the peak.

Every transform is a small callable over the clip dict (``keypoint``
``[M, T, V, 2]``, ``keypoint_score`` ``[M, T, V]``, ``object_xy`` ``[T, K, 2]``,
``object_score`` and ``object_class`` ``[T, K]``, ``img_shape``,
``total_frames``).  A transform returns a new dict and never writes into the
arrays it was given, because the sliding window hands the same arrays out
again for the next, overlapping clip; arrays a transform does not change are
passed on as they are.  Randomness comes only from generators owned by the
transforms (never numpy's global RNG), so test mode is deterministic and
training can be seeded.
"""

from typing import Any, Dict, Optional, Tuple

import numpy as np

# The floor's range and default live in the parameter table (written once there).
from skobj_ros.core.params import KEYPOINT_SCORE_RANGE, KEYPOINT_SCORE_THRESHOLD
from skobj_ros.layout import (COCO17_LEFT, COCO17_RIGHT, IKEA_OBJECT_CLASSES, LEFT_WRIST,
                              MODALITIES, NUM_JOINTS, OBJECT_MODES, RIGHT_WRIST)

#: Points whose score is below this are not drawn (PYSKL's EPS).
HEATMAP_EPS = 1e-3

#: PYSKL trains on a random crop of a 64-pixel resize and feeds 56 pixels.
_TRAIN_UPSCALE = 64.0 / 56.0

_PERSON_KEYS = ('keypoint', 'keypoint_score')
_OBJECT_KEYS = ('object_xy', 'object_score', 'object_class')


# --------------------------------------------------------------------------- heatmaps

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


def _check_shape(shape: Any) -> Tuple[Any, Any]:
    height, width = (int(v) for v in shape)
    if height <= 0 or width <= 0:
        raise ValueError(f'heatmap shape must be positive, got {tuple(shape)!r}')
    return height, width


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
    height, width = _check_shape(shape)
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


# --------------------------------------------------------------------------- clip helpers

def _num_frames(clip: Dict[str, Any]) -> Any:
    frames = int(clip['total_frames'])
    for key, axis in (('keypoint', 1), ('keypoint_score', 1), ('object_xy', 0),
                      ('object_score', 0), ('object_class', 0)):
        if key in clip and np.shape(clip[key])[axis] != frames:
            raise ValueError(f'clip[{key!r}] has {np.shape(clip[key])[axis]} frames, '
                             f'total_frames says {frames}')
    return frames


def clip_persons(clip: Dict[str, Any], num_joints: int = NUM_JOINTS) -> Tuple[Any, Any]:
    """Return keypoints ``[M, T, V, 2]`` and scores ``[M, T, V]``, empty if absent."""
    if 'keypoint' not in clip:
        frames = int(clip['total_frames'])
        return (np.zeros((0, frames, num_joints, 2), np.float32),
                np.zeros((0, frames, num_joints), np.float32))
    kp = np.asarray(clip['keypoint'])
    if 'keypoint_score' in clip:
        score = np.asarray(clip['keypoint_score'])
    else:
        score = np.ones(kp.shape[:3], np.float32)
    return kp, score


def clip_objects(clip: Dict[str, Any]) -> Tuple[Any, Any, Any]:
    """Return object centers ``[T, K, 2]``, scores and classes, empty if absent."""
    if 'object_xy' not in clip:
        frames = int(clip['total_frames'])
        return (np.zeros((frames, 0, 2), np.float32), np.zeros((frames, 0), np.float32),
                np.zeros((frames, 0), np.int64))
    return (np.asarray(clip['object_xy']), np.asarray(clip['object_score']),
            np.asarray(clip['object_class']))


def clip_image_shape(clip: Dict[str, Any]) -> Tuple[Any, Any]:
    height, width = (int(v) for v in clip['img_shape'])
    if height <= 0 or width <= 0:
        raise ValueError(f"img_shape must be positive, got {clip['img_shape']!r}")
    return height, width


def map_xy(xy: np.ndarray, sx: float = 1.0, sy: float = 1.0, tx: float = 0.0,
           ty: float = 0.0) -> Any:
    """Return ``(x * sx + tx, y * sy + ty)`` as a new float32 array."""
    xy = np.asarray(xy)
    out = np.empty(xy.shape, np.float32)
    out[..., 0] = xy[..., 0] * sx + tx
    out[..., 1] = xy[..., 1] * sy + ty
    return out


def _map_points(clip: Dict[str, Any], sx: float = 1.0, sy: float = 1.0, tx: float = 0.0,
                ty: float = 0.0) -> Any:
    """Apply one axis-aligned affine map to skeletons and object centers alike."""
    out = dict(clip)
    for key in ('keypoint', 'object_xy'):
        if key in out:
            out[key] = map_xy(out[key], sx, sy, tx, ty)
    return out


def as_rng(rng: Any) -> Any:
    # default_rng returns a Generator unchanged and seeds a fresh one from None or an int.
    return np.random.default_rng(rng)


# --------------------------------------------------------------------------- transforms

class Compose:
    """Apply transforms in order; the pipeline object the callers hold."""

    def __init__(self, transforms: Any) -> None:
        self.transforms = list(transforms)

    def __call__(self, clip: Dict[str, Any]) -> Any:
        for transform in self.transforms:
            clip = transform(clip)
        return clip

    def __repr__(self) -> str:
        inner = ', '.join(type(t).__name__ for t in self.transforms)
        return f'Compose([{inner}])'


#: The range of ``end_density`` (1 = PYSKL's uniform sampling), checked wherever it is set.
END_DENSITY_RANGE = (1.0, 8.0)


class DropWeakJoints:
    """
    Joints scored below ``threshold`` are missing: score 0 at (0, 0), the package's convention.

    The first transform of every encoder (:func:`~skobj_ros.encoding.pipeline_for`),
    so a joint an estimator publishes with a low score where it saw nothing
    (MMPose, RTMPose and MediaPipe publish all 17) widens no crop box, draws
    no heatmap peak, fills no skeleton-image row and picks no object for the
    wrists. 0 keeps every joint (only score 0 is missing).
    """

    def __init__(self, threshold: float = KEYPOINT_SCORE_THRESHOLD) -> None:
        low, high = KEYPOINT_SCORE_RANGE
        if not low <= float(threshold) <= high:
            raise ValueError(f'keypoint_score_threshold must be in [{low:g}, {high:g}], got '
                             f'{threshold!r}')
        self.threshold = float(threshold)

    def __call__(self, clip: Dict[str, Any]) -> Any:
        out = dict(clip)
        if not self.threshold or 'keypoint_score' not in clip:
            return out
        score = np.asarray(clip['keypoint_score'])
        weak = score < self.threshold
        if not weak.any():
            return out
        out['keypoint_score'] = np.where(weak, 0, score).astype(score.dtype, copy=False)
        out['keypoint'] = np.where(weak[..., None], 0, np.asarray(clip['keypoint'])).astype(
            np.asarray(clip['keypoint']).dtype, copy=False)
        return out


class UniformSampleFrames:
    """
    Pick ``clip_len`` frames spread evenly over the clip, PYSKL's way.

    The clip is cut into ``clip_len`` equal segments and one frame is taken
    from each (``n >= 2 * clip_len``); with ``clip_len <= n < 2 * clip_len``
    ``n - clip_len`` random steps of two frames are spread over an otherwise
    consecutive run; a clip shorter than ``clip_len`` is looped from a start
    frame.  Test mode draws from a fresh ``np.random.RandomState(seed)`` on
    every call, in the order PYSKL's test sampler does (with
    ``p_interval=1``), so the same clip length always gives the same indices
    and they are PYSKL's own (the tests pin indices produced by PYSKL's code).
    Train mode draws from ``rng`` (a ``np.random.Generator``; None seeds a
    fresh one).  ``end_density`` above 1 (not PYSKL's) moves those frames
    toward the clip's end, a frame at fraction ``u`` of it to
    ``1 - (1 - u) ** end_density`` (clips of ``2 * clip_len`` frames or
    more): on a stream the window's newest part, the action to name, gets
    more of the ``clip_len`` frames and its oldest part fewer.  The
    per-frame arrays (``keypoint`` and ``keypoint_score`` on axis 1,
    ``object_*`` on axis 0) are gathered; ``frame_inds`` keeps the
    chosen source indices and ``total_frames`` becomes ``num_clips *
    clip_len``, the new length of those arrays.
    """

    def __init__(self, clip_len: int, num_clips: int = 1, test_mode: bool = True, seed: int = 255,
                 rng: Any = None, end_density: float = 1.0) -> None:
        if int(clip_len) < 1 or int(num_clips) < 1:
            raise ValueError('clip_len and num_clips must be positive')
        low, high = END_DENSITY_RANGE
        if not low <= float(end_density) <= high:
            raise ValueError(f'end_density must be in [{low:g}, {high:g}], got {end_density!r}')
        self.end_density = float(end_density)
        self.clip_len = int(clip_len)
        self.num_clips = int(num_clips)
        self.test_mode = bool(test_mode)
        self.seed = seed
        self.rng: Any = None if self.test_mode else as_rng(rng)

    def _one_clip(self, num_frames: int, index: int, state: Any) -> Any:
        clip_len = self.clip_len
        if self.test_mode:
            rand_int = state.randint
        else:
            def rand_int(high: Any) -> Any:
                return state.integers(0, high)
        if num_frames < clip_len:
            if self.test_mode:
                start = index if num_frames < self.num_clips else \
                    index * num_frames // self.num_clips
            else:
                start = int(rand_int(num_frames))
            return np.arange(start, start + clip_len)
        if num_frames < 2 * clip_len:
            steps = np.zeros(clip_len + 1, np.int64)
            steps[state.choice(clip_len + 1, num_frames - clip_len, replace=False)] = 1
            return np.arange(clip_len) + np.cumsum(steps)[:-1]
        bounds = np.arange(clip_len + 1) * num_frames // clip_len
        return bounds[:-1] + rand_int(np.diff(bounds))

    def frame_indices(self, num_frames: int) -> Any:
        """Return the sampled source frame indices for a clip of ``num_frames``."""
        num_frames = int(num_frames)
        if num_frames < 1:
            raise ValueError('cannot sample frames from an empty clip')
        state = np.random.RandomState(self.seed) if self.test_mode else self.rng
        parts = []
        for index in range(self.num_clips):
            if self.test_mode:
                # PYSKL draws the p_interval ratio and offset first; keep the stream aligned.
                state.rand()
                state.randint(1)
            parts.append(self._one_clip(num_frames, index, state))
        inds = np.mod(np.concatenate(parts), num_frames).astype(np.int64)
        if self.end_density != 1.0 and num_frames >= 2 * self.clip_len:
            u = (inds + 0.5) / num_frames
            inds = np.floor((1.0 - (1.0 - u) ** self.end_density) * num_frames)
            inds = np.clip(inds, 0, num_frames - 1).astype(np.int64)
        return inds

    def __call__(self, clip: Dict[str, Any]) -> Any:
        inds = self.frame_indices(_num_frames(clip))
        out = dict(clip)
        for key in _PERSON_KEYS:
            if key in out:
                out[key] = np.take(np.asarray(out[key]), inds, axis=1)
        for key in _OBJECT_KEYS:
            if key in out:
                out[key] = np.take(np.asarray(out[key]), inds, axis=0)
        out['frame_inds'] = inds
        out['total_frames'] = int(inds.size)
        out['clip_len'] = self.clip_len
        out['num_clips'] = self.num_clips
        return out


class SelectObjects:
    """
    Choose which object instances become heatmap peaks (the paper's two modes).

    ``'all'`` keeps every instance with ``score >= score_threshold``.
    ``'most_relevant'`` keeps, per frame and class, the one instance above
    the threshold whose summed Euclidean distance to both wrists (COCO 9 and
    10) is least, taking for each instance the closest person among those
    whose both wrists have score > 0; in a frame without such a person it
    keeps the class's highest-scoring instance.  Ties go to the lower
    instance index.  Dropped instances get score 0 and class -1 (their
    centers are left as they are).
    """

    def __init__(self, mode: str = 'all', score_threshold: float = 0.1) -> None:
        if mode not in OBJECT_MODES:
            raise ValueError(f'mode must be one of {OBJECT_MODES}, got {mode!r}')
        self.mode = mode
        self.score_threshold = float(score_threshold)

    def _nearest_to_hands(self, clip: Dict[str, Any], xy: np.ndarray, score: Any, cls: Any,
                          keep: Any) -> Any:
        kp, kp_score = clip_persons(clip)
        wrists = kp[:, :, [LEFT_WRIST, RIGHT_WRIST]].astype(np.float64)      # [M, T, 2, 2]
        hands = (kp_score[:, :, LEFT_WRIST] > 0) & (kp_score[:, :, RIGHT_WRIST] > 0)
        diff = xy[None, :, :, None, :].astype(np.float64) - wrists[:, :, None, :, :]
        dist = np.sqrt((diff ** 2).sum(-1)).sum(-1)                           # [M, T, K]
        dist = np.where(hands[:, :, None], dist, np.inf).min(axis=0, initial=np.inf)
        cost = np.where(hands.any(axis=0)[:, None], dist, -score.astype(np.float64))

        classes = np.arange(int(cls[keep].max()) + 1)
        candidate = keep[:, :, None] & (cls[:, :, None] == classes)          # [T, K, C]
        best = np.argmin(np.where(candidate, cost[:, :, None], np.inf), axis=1)
        frame, klass = np.nonzero(candidate.any(axis=1))
        chosen = np.zeros_like(keep)
        chosen[frame, best[frame, klass]] = True
        return chosen

    def __call__(self, clip: Dict[str, Any]) -> Any:
        out = dict(clip)
        if 'object_score' not in clip:
            return out
        xy, score, cls = clip_objects(clip)
        keep = (score >= self.score_threshold) & (cls >= 0)
        if self.mode == 'most_relevant' and keep.any():
            keep = self._nearest_to_hands(clip, xy, score, cls, keep)
        out['object_score'] = np.where(keep, score, 0).astype(np.float32)
        out['object_class'] = np.where(keep, cls, -1).astype(np.int64)
        return out


class PoseCompact:
    """
    Crop the clip to one box around everyone, as PYSKL's PoseCompact does.

    The tight box covers the joints of all persons and frames that count as
    present: score > 0 and not at exactly (0, 0), the detectors' placeholder
    for a missing joint.  If it is narrower or lower than ``threshold`` pixels
    the clip is returned unchanged.  Otherwise it is grown by ``padding``
    about its center, ``hw_ratio`` (a float or an (h/w min, h/w max) pair;
    None for no constraint) widens the shorter side, and the corners are
    truncated to integers (clipped to the image unless ``allow_imgpad``).
    Skeletons and object centers are shifted by the box origin and
    ``img_shape`` becomes the box size.  Objects do not enlarge the box, so
    objects far from the people may fall off the canvas, as in training.  A
    clip with no present joint at all (objects only) is boxed around its
    object centers with score > 0 instead, so the objects stream still gets a
    useful crop; with neither, the clip is unchanged.  All points are shifted,
    missing ones included: their score, not their position, marks them.
    """

    def __init__(self, padding: float = 0.25, threshold: float = 10, hw_ratio: Any = 1.0,
                 allow_imgpad: bool = True) -> None:
        if padding < 0:
            raise ValueError('padding must be non-negative')
        self.padding = float(padding)
        self.threshold = threshold
        if hw_ratio is not None and np.ndim(hw_ratio) == 0:
            hw_ratio = (hw_ratio, hw_ratio)
        self.hw_ratio = None if hw_ratio is None else tuple(float(r) for r in hw_ratio)
        self.allow_imgpad = allow_imgpad

    @staticmethod
    def _present(xy: np.ndarray, score: Any, extra: bool = True) -> Any:
        xy = np.asarray(xy, np.float64)
        with np.errstate(invalid='ignore'):
            mask = (np.asarray(score) > 0) & extra & np.isfinite(xy).all(-1)
        mask &= ~((xy[..., 0] == 0) & (xy[..., 1] == 0))
        return xy[mask]

    def box(self, clip: Dict[str, Any]) -> Optional[Tuple[Any, Any, Any, Any]]:
        """Return the integer crop ``(x0, y0, x1, y1)``, or None to leave the clip alone."""
        kp, kp_score = clip_persons(clip)
        points = self._present(kp, kp_score)
        if not len(points):
            obj_xy, obj_score, obj_cls = clip_objects(clip)
            points = self._present(obj_xy, obj_score, obj_cls >= 0)
        if not len(points):
            return None
        min_x, min_y = points.min(axis=0)
        max_x, max_y = points.max(axis=0)
        if max_x - min_x < self.threshold or max_y - min_y < self.threshold:
            return None
        cx, cy = (max_x + min_x) / 2, (max_y + min_y) / 2
        half_w = (max_x - min_x) / 2 * (1 + self.padding)
        half_h = (max_y - min_y) / 2 * (1 + self.padding)
        if self.hw_ratio is not None:
            half_h = max(self.hw_ratio[0] * half_w, half_h)
            half_w = max(half_h / self.hw_ratio[1], half_w)
        x0, x1 = cx - half_w, cx + half_w
        y0, y1 = cy - half_h, cy + half_h
        if not self.allow_imgpad:
            height, width = clip_image_shape(clip)
            x0, y0, x1, y1 = max(0.0, x0), max(0.0, y0), min(width, x1), min(height, y1)
        x0, y0, x1, y1 = int(x0), int(y0), int(x1), int(y1)
        if x1 <= x0 or y1 <= y0:      # people entirely outside the image (allow_imgpad=False)
            return None
        return x0, y0, x1, y1

    def __call__(self, clip: Dict[str, Any]) -> Any:
        box = self.box(clip)
        if box is None:
            return dict(clip)
        x0, y0, x1, y1 = box
        out = _map_points(clip, tx=-x0, ty=-y0)
        out['img_shape'] = (y1 - y0, x1 - x0)
        out['crop_box'] = box
        return out


class Resize:
    """
    Scale the canvas to ``scale = (H, W)`` without keeping the aspect ratio.

    Unlike PYSKL's ``(w, h)``, ``scale`` is ``(H, W)`` like every shape in
    this package; an int means a square.  Skeletons and object centers are
    scaled by ``W / w`` and ``H / h``.
    """

    def __init__(self, scale: Any) -> None:
        if np.ndim(scale) == 0:
            scale = (scale, scale)
        self.scale = _check_shape(scale)

    def __call__(self, clip: Dict[str, Any]) -> Any:
        height, width = clip_image_shape(clip)
        new_h, new_w = self.scale
        out = _map_points(clip, sx=new_w / width, sy=new_h / height)
        out['img_shape'] = (new_h, new_w)
        return out


class RandomResizedCrop:
    """
    Crop a random box of random area and aspect ratio (training only).

    PYSKL's keypoint version: up to ``max_attempts`` candidates with area
    fraction uniform in ``area_range`` and aspect ratio ``w / h``
    log-uniform in ``aspect_ratio_range``; the first that fits the canvas is
    placed uniformly at random, else the central square is taken.  Points are
    shifted into the crop (objects too) and ``img_shape`` becomes its size;
    a later Resize brings it back to the network's input size.
    """

    def __init__(self, area_range: Any = (0.56, 1.0), aspect_ratio_range: Any = (3 / 4, 4 / 3),
                 rng: Any = None, max_attempts: int = 10) -> None:
        if not 0 < area_range[0] <= area_range[1] <= 1:
            raise ValueError(f'bad area_range {area_range!r}')
        if not 0 < aspect_ratio_range[0] <= aspect_ratio_range[1]:
            raise ValueError(f'bad aspect_ratio_range {aspect_ratio_range!r}')
        self.area_range = tuple(float(a) for a in area_range)
        self.aspect_ratio_range = tuple(float(a) for a in aspect_ratio_range)
        self.rng = as_rng(rng)
        self.max_attempts = int(max_attempts)

    def crop_box(self, img_shape: Any) -> Tuple[Any, Any, Any, Any]:
        """Return a random ``(x0, y0, x1, y1)`` inside an ``(h, w)`` canvas."""
        height, width = (int(v) for v in img_shape)
        log_ratio = np.log(self.aspect_ratio_range)
        ratio = np.exp(self.rng.uniform(log_ratio[0], log_ratio[1], self.max_attempts))
        area = self.rng.uniform(*self.area_range, self.max_attempts) * height * width
        crop_w = np.round(np.sqrt(area * ratio)).astype(np.int64)
        crop_h = np.round(np.sqrt(area / ratio)).astype(np.int64)
        fits = np.nonzero((crop_w >= 1) & (crop_h >= 1) & (crop_w <= width)
                          & (crop_h <= height))[0]
        if len(fits):
            crop_w, crop_h = int(crop_w[fits[0]]), int(crop_h[fits[0]])
            x0 = int(self.rng.integers(0, width - crop_w + 1))
            y0 = int(self.rng.integers(0, height - crop_h + 1))
        else:
            crop_w = crop_h = min(height, width)
            x0, y0 = (width - crop_w) // 2, (height - crop_h) // 2
        return x0, y0, x0 + crop_w, y0 + crop_h

    def __call__(self, clip: Dict[str, Any]) -> Any:
        x0, y0, x1, y1 = self.crop_box(clip_image_shape(clip))
        out = _map_points(clip, tx=-x0, ty=-y0)
        out['img_shape'] = (y1 - y0, x1 - x0)
        return out


class Flip:
    """
    Mirror the clip horizontally with probability ``flip_ratio`` (training only).

    As PYSKL's Flip, ``x`` becomes ``w - x`` (skeletons and objects) and the
    left/right joints swap, so the mirrored person's left wrist lands in the
    right-wrist channel, where a real person seen mirrored would put it;
    objects keep their class.
    ``clip['flip']`` records the draw.
    """

    def __init__(self, flip_ratio: float = 0.5, left: Any = COCO17_LEFT, right: Any = COCO17_RIGHT,
                 rng: Any = None) -> None:
        if len(left) != len(right):
            raise ValueError('left and right joint lists differ in length')
        self.flip_ratio = float(flip_ratio)
        self.left = tuple(int(i) for i in left)
        self.right = tuple(int(i) for i in right)
        self.rng = as_rng(rng)

    def _order(self, num_joints: int) -> Any:
        order = np.arange(num_joints)
        if self.left and max(self.left + self.right) >= num_joints:
            raise ValueError(f'left/right joints exceed the {num_joints} joints of the clip')
        order[list(self.left)] = self.right
        order[list(self.right)] = self.left
        return order

    def __call__(self, clip: Dict[str, Any]) -> Any:
        flip = bool(self.rng.random() < self.flip_ratio)
        if not flip:
            out = dict(clip)
            out['flip'] = False
            return out
        _, width = clip_image_shape(clip)
        out = _map_points(clip, sx=-1.0, tx=float(width))
        for key in _PERSON_KEYS:
            if key in out:
                values = np.asarray(out[key])
                out[key] = values[:, :, self._order(values.shape[2])]
        out['flip'] = True
        return out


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
        frames = _num_frames(clip)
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


# --------------------------------------------------------------------------- pipelines

def build_pipeline(clip_len: int, heatmap_size: Any, modality: str = 'both',
                   object_mode: str = 'all', object_score_threshold: float = 0.1,
                   sigma: float = 0.6, train: bool = False, rng: Any = None,
                   num_joints: int = NUM_JOINTS,
                   num_object_classes: int = len(IKEA_OBJECT_CLASSES),
                   end_density: float = 1.0) -> Any:
    """
    Build the encoder used everywhere, as a :class:`Compose`.

    Test (``train=False``, deterministic): UniformSampleFrames(test) ->
    SelectObjects -> PoseCompact -> Resize(heatmap_size) -> GenerateHeatmaps.
    Train: UniformSampleFrames(train) -> SelectObjects -> PoseCompact ->
    Resize(heatmap_size * 64 / 56) -> RandomResizedCrop -> Resize(heatmap_size)
    -> Flip -> GenerateHeatmaps, PYSKL's augmentation; the first resize is to
    a fixed size rather than PYSKL's short side of 64 because PoseCompact's
    box is already square.  ``heatmap_size`` is an int or ``(H, W)``.  All
    random transforms share one generator: ``rng`` (a Generator or a seed;
    None for a fresh unseeded one).  PYSKL evaluates at 64 pixels while
    training at 56; pass the test size you want explicitly.  ``end_density``:
    see :class:`UniformSampleFrames` (1 = PYSKL's sampling).
    """
    if modality not in MODALITIES:
        raise ValueError(f'modality must be one of {MODALITIES}, got {modality!r}')
    size = (heatmap_size, heatmap_size) if np.ndim(heatmap_size) == 0 else heatmap_size
    size = _check_shape(size)
    heatmaps = GenerateHeatmaps(sigma=sigma, num_joints=num_joints,
                                num_object_classes=num_object_classes, modality=modality)
    select = SelectObjects(mode=object_mode, score_threshold=object_score_threshold)
    if not train:
        return Compose([UniformSampleFrames(clip_len, test_mode=True, end_density=end_density),
                        select, PoseCompact(), Resize(size), heatmaps])
    rng = as_rng(rng)
    upscaled = tuple(int(round(s * _TRAIN_UPSCALE)) for s in size)
    return Compose([UniformSampleFrames(clip_len, test_mode=False, rng=rng,
                                        end_density=end_density), select, PoseCompact(),
                    Resize(upscaled), RandomResizedCrop(rng=rng), Resize(size),
                    Flip(rng=rng), heatmaps])


def encode_clip(clip: Dict[str, Any], **kwargs: Any) -> Any:
    """
    Encode one clip dict to ``[C, T, H, W]`` float32 with :func:`build_pipeline`.

    For one-off use (scripts, tests); a node should build the pipeline once
    and call it per window.
    """
    return build_pipeline(**kwargs)(clip)['imgs']
