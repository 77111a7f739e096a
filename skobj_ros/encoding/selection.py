"""
What of a clip the model sees: joints above the score floor, the objects the mode keeps.

:class:`DropWeakJoints` zeroes joints below ``keypoint_score_threshold``
(the floor lives in the parameter table); :class:`SelectObjects` keeps every
object instance above the score threshold, or per frame and class the one
nearest both wrists (the paper's two object modes).
"""

from typing import Any, Dict

import numpy as np
from skobj_ros.core.params import KEYPOINT_SCORE_RANGE, KEYPOINT_SCORE_THRESHOLD
from skobj_ros.encoding.clips import clip_objects, clip_persons
from skobj_ros.layout import LEFT_WRIST, OBJECT_MODES, RIGHT_WRIST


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
