"""
Where the points land: PYSKL's crop to the persons, resize, random crop and flip.

Each transform maps every point of a clip (joints and object centers
alike, :func:`~skobj_ros.encoding.clips.map_points`) and updates
``img_shape``; the random ones draw from their own ``rng``.
"""

from typing import Any, Dict, Optional, Tuple

import numpy as np
from skobj_ros.encoding.clips import (as_rng, check_shape, clip_image_shape, clip_objects,
                                      clip_persons, map_points, PERSON_KEYS)
from skobj_ros.layout import COCO17_LEFT, COCO17_RIGHT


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
        out = map_points(clip, tx=-x0, ty=-y0)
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
        self.scale = check_shape(scale)

    def __call__(self, clip: Dict[str, Any]) -> Any:
        height, width = clip_image_shape(clip)
        new_h, new_w = self.scale
        out = map_points(clip, sx=new_w / width, sy=new_h / height)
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
        out = map_points(clip, tx=-x0, ty=-y0)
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
        out = map_points(clip, sx=-1.0, tx=float(width))
        for key in PERSON_KEYS:
            if key in out:
                values = np.asarray(out[key])
                out[key] = values[:, :, self._order(values.shape[2])]
        out['flip'] = True
        return out
