"""
The 2D-CNN's encoder: a whole clip (or window) becomes one RGB image, VA-CNN's way.

VA-CNN (and the paper's 2D-CNN, which is VA-CNN without the view-adaptation
module) writes a skeleton sequence as an image: one column per frame, one
row per joint in a fixed order, the coordinates as colours,

    u = 255 * (v - c_min) / (c_max - c_min),

with ``c_min`` / ``c_max`` the minimum and maximum of all joint coordinates
of the training set (two scalars, stored in the checkpoint and used
unchanged online).  With 2D skeletons R = x, G = y and B = 0.  The paper
appends one row per object class below the joints, holding the object
center of the *most relevant* instance of that class in that frame -- the
one with the least summed distance to both wrists, the PC3D encoder's
``most_relevant`` mode (:class:`~skobj_ros.encoding.pipeline.SelectObjects`,
reused here, not re-implemented) -- and zeros where the class is absent
(black).  A joint missed in some frames (score below
:data:`~skobj_ros.encoding.pipeline.HEATMAP_EPS`, the rule PC3D's heatmaps use)
is drawn where it was nearest seen in the window
(:func:`fill_from_nearest_frame`: a black pixel in a joint's row reads as a
jump to the image corner, and cost the 2D-CNN 6.3 points of window top-1
with 20 % of the joints missed, 0.7 filled, on the validation scenes); a
joint never seen in the window, or a missing object (score below
``object_score_threshold``), is 0 in all three channels.

VA-CNN encodes one person.  When a window has several, the **main person**
is the one whose joints are the most confident over the clip: the largest
sum of joint scores counted at or above the joint threshold (first person
on a tie).  Its wrists also pick the most relevant objects.

The image ``[3, R, T]`` is then resized to the network's input size with
OpenCV's bilinear interpolation and shifted by VA-CNN's ``center`` (minus
:data:`PIXEL_CENTER` on every channel), which is what the network sees.
Training adds VA-CNN-style augmentation: a random rotation of the
coordinates (about the main person's mean joint, up to
:data:`ROTATION_RAD`) and the PC3D encoder's horizontal flip with the
left/right joint swap.
"""

from typing import Any, Dict, Optional, Tuple

import cv2
import numpy as np

from skobj_ros.encoding.clips import (as_rng, clip_image_shape, clip_objects, clip_persons,
                                      map_xy)
from skobj_ros.encoding.geometry import Flip
from skobj_ros.encoding.heatmaps import HEATMAP_EPS
from skobj_ros.encoding.pipeline import Compose
from skobj_ros.encoding.selection import SelectObjects
from skobj_ros.layout import IKEA_OBJECT_CLASSES, MODALITIES, NUM_JOINTS

#: VA-CNN's ``center``: subtracted from every channel after resizing.
PIXEL_CENTER = 110.0

#: VA-CNN rotates its training skeletons by up to 0.3 rad about each axis; in 2D, about one.
ROTATION_RAD = 0.3

#: The network input of ResNet-50 (height, width).
DEFAULT_INPUT_SIZE = (224, 224)

_FULL = 255.0


def _check_range(c_min: float, c_max: float) -> Tuple[Any, Any]:
    c_min, c_max = float(c_min), float(c_max)
    if not (np.isfinite(c_min) and np.isfinite(c_max) and c_max > c_min):
        raise ValueError(f'need finite c_min < c_max, got c_min={c_min!r}, c_max={c_max!r}')
    return c_min, c_max


def skeleton_image(points: Any, valid: Any, c_min: float, c_max: float) -> Any:
    """
    Encode ``points`` ``[T, R, 2]`` (pixels) as VA-CNN's image, float32 ``[3, R, T]`` in [0, 255].

    Row ``r``, column ``t`` holds point ``r`` of frame ``t``: R =
    ``255 * (x - c_min) / (c_max - c_min)``, G the same of ``y`` (both
    clipped to [0, 255]), B = 0.  Where ``valid`` (bool ``[T, R]``) is False,
    or a coordinate is not finite, all three channels are 0.
    """
    c_min, c_max = _check_range(c_min, c_max)
    points = np.asarray(points, np.float64)
    valid = np.asarray(valid, bool)
    if points.ndim != 3 or points.shape[-1] != 2 or valid.shape != points.shape[:2]:
        raise ValueError(f'expected points [T, R, 2] and valid [T, R], got {points.shape} and '
                         f'{valid.shape}')
    with np.errstate(invalid='ignore'):
        valid = valid & np.isfinite(points).all(axis=-1)
        u = np.clip(_FULL * (points - c_min) / (c_max - c_min), 0.0, _FULL)
    image = np.zeros((3,) + valid.T.shape, np.float32)
    image[:2] = np.where(valid[..., None], u, 0.0).transpose(2, 1, 0)
    return image


def fill_from_nearest_frame(points: np.ndarray, valid: np.ndarray) -> Tuple[Any, Any]:
    """
    Return ``(points, valid)`` with each missing entry taken from its row's nearest valid frame.

    ``points`` ``[T, R, 2]``, ``valid`` ``[T, R]``.  A joint the estimator
    missed in some frames of the window is drawn where it was last (or next)
    seen instead of as a black pixel, which the image would otherwise read as
    motion; a row never valid in the window stays missing.  Ties between an
    earlier and a later frame go to the earlier one.
    """
    frames = valid.shape[0]
    if frames == 0 or valid.all():
        return points, valid
    index = np.arange(frames)[:, None]
    before = np.maximum.accumulate(np.where(valid, index, -1), axis=0)
    after = np.minimum.accumulate(np.where(valid, index, frames)[::-1], axis=0)[::-1]
    use_after = (before < 0) | ((after < frames) & (after - index < index - before))
    source = np.where(use_after, after, before)
    seen: np.ndarray = np.asarray(valid.any(axis=0))
    source = np.where(seen[None], source, 0)
    rows = np.broadcast_to(np.arange(valid.shape[1])[None], valid.shape)
    filled = points[source, rows]
    return filled, np.broadcast_to(seen[None], valid.shape).copy()


def main_person(score: Any, threshold: float = HEATMAP_EPS) -> Optional[int]:
    """
    Return the index of the person with the most confident joints, or None without persons.

    ``score`` is ``[M, T, V]``; a person's confidence is the sum of its
    joint scores at or above ``threshold`` over the whole clip (non-finite
    scores count 0); ties go to the first person.
    """
    score = np.asarray(score, np.float64)
    if score.ndim != 3 or score.shape[0] == 0:
        return None
    with np.errstate(invalid='ignore'):
        counted = np.where(np.isfinite(score) & (score >= threshold), score, 0.0)
    return int(np.argmax(counted.sum(axis=(1, 2))))


#: Pixels of the longer image side the colour range is measured in: points of a camera of
#: another size are scaled to it first, so a 1280x720 camera colours a worker as a 1920x1080
#: camera with the same view does (a no-op on 1920-wide images, IKEA ASM's and the synthetic
#: set's, so checkpoints' stored ranges keep their meaning).
REFERENCE_SIDE = 1920.0


def reference_scale(clip: Dict[str, Any]) -> float:
    """Return the factor from the clip's pixels to :data:`REFERENCE_SIDE` (1 without img_shape)."""
    shape = clip.get('img_shape')
    if shape is None:
        return 1.0
    side = max(float(v) for v in shape)
    return REFERENCE_SIDE / side if side > 0 else 1.0


def coordinate_range(clips: Any, threshold: float = HEATMAP_EPS) -> Tuple[Any, Any]:
    """
    Return ``(c_min, c_max)``: the extremes of every valid joint coordinate of ``clips``.

    Over x and y together and every person, frame and joint whose score is
    at or above ``threshold`` (VA-CNN's "all joint coordinates of the
    training data"); objects do not widen the range.
    """
    low, high = np.inf, -np.inf
    for clip in clips:
        kp, score = clip_persons(clip)
        with np.errstate(invalid='ignore'):
            ok = (np.asarray(score) >= threshold) & np.isfinite(kp).all(-1)
        if ok.any():
            values = np.asarray(kp, np.float64)[ok] * reference_scale(clip)
            low, high = min(low, float(values.min())), max(high, float(values.max()))
    if not high > low:
        raise ValueError('no valid joint coordinates to compute c_min / c_max from')
    return low, high


class MainPerson:
    """Keep only the main person of the clip (see :func:`main_person`), as VA-CNN encodes one."""

    def __init__(self, threshold: float = HEATMAP_EPS) -> None:
        self.threshold = float(threshold)

    def __call__(self, clip: Dict[str, Any]) -> Any:
        out = dict(clip)
        if 'keypoint' not in clip:
            return out
        kp, score = clip_persons(clip)
        index = main_person(score, self.threshold)
        if index is None:
            return out
        out['keypoint'] = kp[index:index + 1]
        out['keypoint_score'] = score[index:index + 1]
        out['main_person'] = index
        return out


class RandomRotate:
    """
    Rotate all points by a random angle in ``[-max_angle, max_angle]`` (training only).

    The 2D counterpart of VA-CNN's training rotation: about the main person's
    mean valid joint (the image center without one), so the body stays
    where it was and only its orientation changes; objects turn with it.
    """

    def __init__(self, max_angle: Any = ROTATION_RAD, threshold: float = HEATMAP_EPS,
                 rng: Any = None) -> None:
        self.max_angle = float(max_angle)
        self.threshold = float(threshold)
        self.rng = as_rng(rng)

    def __call__(self, clip: Dict[str, Any]) -> Any:
        angle = float(self.rng.uniform(-self.max_angle, self.max_angle))
        kp, score = clip_persons(clip)
        with np.errstate(invalid='ignore'):
            ok = (score >= self.threshold) & np.isfinite(kp).all(-1)
        if ok.any():
            cx, cy = np.asarray(kp, np.float64)[ok].mean(axis=0)
        else:
            height, width = clip_image_shape(clip)
            cx, cy = width / 2.0, height / 2.0
        cos, sin = np.cos(angle), np.sin(angle)
        out = dict(clip)
        for key in ('keypoint', 'object_xy'):
            if key in out:
                xy = np.asarray(out[key], np.float64)
                dx, dy = xy[..., 0] - cx, xy[..., 1] - cy
                rotated = np.stack([cx + cos * dx - sin * dy, cy + sin * dx + cos * dy], -1)
                out[key] = map_xy(rotated)
        out['rotation'] = angle
        return out


class SkeletonImage:
    """
    Render the clip into the 2D-CNN's input ``clip['imgs']``, ``[3, H, W]`` float32.

    Rows are the ``num_joints`` joints of the (first) person (modality
    ``'skeleton'`` or ``'both'``) followed by one row per object class
    (``'objects'`` or ``'both'``) holding the object instance left in that
    frame by :class:`SelectObjects` in ``most_relevant`` mode (one per class
    and frame).  The ``[3, R, T]`` image of :func:`skeleton_image` is resized
    to ``input_size`` (H, W) with ``cv2.INTER_LINEAR`` and shifted by
    ``-PIXEL_CENTER``; ``clip['skeleton_image']`` keeps the image before
    resizing.
    """

    def __init__(self, c_min: float, c_max: float, input_size: Any = DEFAULT_INPUT_SIZE,
                 modality: str = 'both', num_joints: int = NUM_JOINTS,
                 num_object_classes: int = len(IKEA_OBJECT_CLASSES),
                 joint_threshold: Any = HEATMAP_EPS) -> None:
        if modality not in MODALITIES:
            raise ValueError(f'modality must be one of {MODALITIES}, got {modality!r}')
        self.c_min, self.c_max = _check_range(c_min, c_max)
        height, width = (int(v) for v in input_size)
        if height < 1 or width < 1:
            raise ValueError(f'input_size must be positive, got {tuple(input_size)!r}')
        self.input_size = (height, width)
        self.modality = modality
        self.num_joints = int(num_joints)
        self.num_object_classes = int(num_object_classes)
        self.joint_threshold = float(joint_threshold)

    def rows(self, clip: Dict[str, Any]) -> Tuple[Any, Any]:
        """Return ``(points [T, R, 2], valid [T, R])`` of the clip's encoded rows."""
        frames = int(clip['total_frames'])
        points, valid = [], []
        if self.modality in ('skeleton', 'both'):
            kp, score = clip_persons(clip, self.num_joints)
            if kp.shape[2] != self.num_joints:
                raise ValueError(f'clip has {kp.shape[2]} joints, expected {self.num_joints}')
            if kp.shape[1] != frames:
                raise ValueError(f"clip['keypoint'] has {kp.shape[1]} frames, total_frames "
                                 f'says {frames}')
            if kp.shape[0]:
                with np.errstate(invalid='ignore'):
                    seen = np.asarray(score[0]) >= self.joint_threshold
                joints, seen = fill_from_nearest_frame(np.asarray(kp[0], np.float64), seen)
                points.append(joints)
                valid.append(seen)
            else:
                points.append(np.zeros((frames, self.num_joints, 2)))
                valid.append(np.zeros((frames, self.num_joints), bool))
        if self.modality in ('objects', 'both'):
            xy, score, cls = clip_objects(clip)
            if cls.shape[0] != frames:
                raise ValueError(f"clip['object_class'] has {cls.shape[0]} frames, "
                                 f'total_frames says {frames}')
            if cls.size and cls.max() >= self.num_object_classes:
                raise ValueError(f'object class {int(cls.max())} outside the '
                                 f'{self.num_object_classes} object rows')
            obj = np.zeros((frames, self.num_object_classes, 2))
            ok = np.zeros((frames, self.num_object_classes), bool)
            frame, slot = np.nonzero(cls >= 0)  # what SelectObjects kept: one per class
            obj[frame, cls[frame, slot]] = xy[frame, slot]
            ok[frame, cls[frame, slot]] = True
            points.append(obj)
            valid.append(ok)
        return (np.concatenate(points, axis=1) * reference_scale(clip),
                np.concatenate(valid, axis=1))

    def __call__(self, clip: Dict[str, Any]) -> Any:
        points, valid = self.rows(clip)
        image = skeleton_image(points, valid, self.c_min, self.c_max)
        height, width = self.input_size
        resized = cv2.resize(np.ascontiguousarray(image.transpose(1, 2, 0)), (width, height),
                             interpolation=cv2.INTER_LINEAR)
        out = dict(clip)
        out['skeleton_image'] = image
        out['imgs'] = np.ascontiguousarray(resized.transpose(2, 0, 1)) - np.float32(PIXEL_CENTER)
        return out


def build_skeleton_image_pipeline(c_min: float, c_max: float, input_size: Any = DEFAULT_INPUT_SIZE,
                                  modality: str = 'both', object_mode: str = 'most_relevant',
                                  object_score_threshold: float = 0.1, train: bool = False,
                                  rng: Any = None, num_joints: int = NUM_JOINTS,
                                  num_object_classes: int = len(IKEA_OBJECT_CLASSES)) -> Any:
    """
    Build the 2D-CNN encoder as a :class:`Compose` (the counterpart of ``build_pipeline``).

    Test (deterministic): MainPerson -> SelectObjects(most_relevant) ->
    SkeletonImage.  Train: MainPerson -> RandomRotate -> Flip ->
    SelectObjects -> SkeletonImage, all random transforms drawing from one
    generator ``rng``.  The clip keeps all its frames (VA-CNN encodes the
    whole trimmed clip; online, the window).  ``object_mode`` must be
    ``most_relevant``: one row per class holds one object.
    """
    if object_mode != 'most_relevant':
        raise ValueError(f'the 2D-CNN encodes one object per class: object_mode must be '
                         f"'most_relevant', got {object_mode!r}")
    image = SkeletonImage(c_min, c_max, input_size, modality, num_joints, num_object_classes)
    select = SelectObjects(mode='most_relevant', score_threshold=object_score_threshold)
    if not train:
        return Compose([MainPerson(), select, image])
    rng = as_rng(rng)
    return Compose([MainPerson(), RandomRotate(rng=rng), Flip(rng=rng), select, image])
