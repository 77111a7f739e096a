"""
What every transform reads from a clip: persons, objects, the image, the frame count.

A clip is PYSKL's dict (``keypoint [M, T, V, 2]``, ``keypoint_score``,
``object_xy [T, K, 2]``, ``object_score``, ``object_class``, ``img_shape``,
``total_frames``); these helpers read it the same way for the heatmap
transforms (:mod:`.pipeline`) and the skeleton image
(:mod:`.skeleton_image`), absent fields as empty arrays.
"""

from typing import Any, Dict, Tuple

import numpy as np
from skobj_ros.layout import NUM_JOINTS


PERSON_KEYS = ('keypoint', 'keypoint_score')


OBJECT_KEYS = ('object_xy', 'object_score', 'object_class')


def check_shape(shape: Any) -> Tuple[Any, Any]:
    height, width = (int(v) for v in shape)
    if height <= 0 or width <= 0:
        raise ValueError(f'heatmap shape must be positive, got {tuple(shape)!r}')
    return height, width


def clip_frames(clip: Dict[str, Any]) -> Any:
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


def map_points(clip: Dict[str, Any], sx: float = 1.0, sy: float = 1.0, tx: float = 0.0,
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
