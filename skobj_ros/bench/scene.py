"""
The benchmark's load: two people working at a table among 10 parts of every class.

Deterministic (seeded) and cheap to evaluate frame by frame, so the online
publisher, the encoder benchmark and the inference windows all describe the
same heavy scene: 2 persons x 17 joints and 70 object instances per frame
(the issue's "2 persons and 10 objects per class").
"""

import numpy as np

from skobj_ros.layout import IKEA_OBJECT_CLASSES, LEFT_WRIST, RIGHT_WRIST

IMG_SHAPE = (1080, 1920)

#: An upright COCO-17 body of unit height, y down (nose, eyes, ears, shoulders, elbows,
#: wrists, hips, knees, ankles).
_BODY = np.array([
    [0.0, -0.45], [-0.03, -0.47], [0.03, -0.47], [-0.06, -0.45], [0.06, -0.45],
    [-0.12, -0.3], [0.12, -0.3], [-0.18, -0.12], [0.18, -0.12], [-0.2, 0.02],
    [0.2, 0.02], [-0.08, 0.05], [0.08, 0.05], [-0.08, 0.28], [0.08, 0.28],
    [-0.08, 0.5], [0.08, 0.5]], dtype=np.float64)


class Scene:
    """
    ``frame(t)`` returns one frame at time ``t`` (s) as detector output.

    Each person sways and reaches with both hands; each object instance
    drifts slowly around its place (held ones follow a wrist). Scores are
    spread below one and a few joints per frame are missing (score 0,
    coordinates 0), as pose estimators report them.
    """

    def __init__(self, seed=0, persons=2, per_class=10, num_classes=len(IKEA_OBJECT_CLASSES),
                 img_shape=IMG_SHAPE):
        rng = np.random.default_rng(seed)
        h, w = img_shape
        self.img_shape = img_shape
        self.persons = persons
        self.centers = np.stack([np.linspace(0.35, 0.65, persons) * w,
                                 np.full(persons, 0.5 * h)], axis=1)
        self.height = rng.uniform(0.55, 0.7, persons) * h
        self.phase = rng.uniform(0, 2 * np.pi, persons)
        k = per_class * num_classes
        self.classes = np.repeat(np.arange(num_classes), per_class)
        self.places = np.stack([rng.uniform(0.15, 0.85, k) * w, rng.uniform(0.45, 0.9, k) * h],
                               axis=1)
        self.object_scores = rng.uniform(0.3, 1.0, k)
        self.object_phase = rng.uniform(0, 2 * np.pi, k)
        self.rng = np.random.default_rng(seed + 1)

    def frame(self, t):
        """Return ``(keypoints [M, V, 2], scores [M, V], xy [K, 2], scores [K], classes [K])``."""
        rng = self.rng
        body = _BODY[None] * self.height[:, None, None]                     # [M, V, 2]
        sway = 0.02 * self.height * np.sin(0.7 * t + self.phase)
        kp = body + self.centers[:, None, :]
        kp[:, :, 0] += sway[:, None]
        reach = 0.12 * self.height[:, None] * np.sin(2.1 * t + self.phase)[:, None]
        kp[:, [LEFT_WRIST, RIGHT_WRIST], 0] += reach * np.array([-1.0, 1.0])
        kp[:, [LEFT_WRIST, RIGHT_WRIST], 1] -= np.abs(reach)
        kp += rng.normal(0, 1.5, kp.shape)
        score = rng.uniform(0.5, 1.0, kp.shape[:2])
        missing = rng.random(kp.shape[:2]) < 0.03
        score[missing] = 0.0
        kp[missing] = 0.0
        xy = self.places + 6.0 * np.stack([np.sin(0.5 * t + self.object_phase),
                                           np.cos(0.4 * t + self.object_phase)], axis=1)
        xy[:self.persons] = kp[:, RIGHT_WRIST] + 10.0  # person i holds part i (class 0)
        scores = np.clip(self.object_scores + rng.normal(0, 0.03, len(xy)), 0.15, 1.0)
        return (kp.astype(np.float32), score.astype(np.float32), xy.astype(np.float32),
                scores.astype(np.float32), self.classes.copy())

    def clip(self, seconds=2.0, fps=30.0, start=0.0):
        """Return ``seconds`` of frames as a clip dict (the window the node would cut)."""
        frames = [self.frame(start + i / fps) for i in range(int(round(seconds * fps)))]
        kp, ks, xy, os_, oc = (np.stack(parts) for parts in zip(*frames))
        return {'keypoint': kp.transpose(1, 0, 2, 3).copy(),
                'keypoint_score': ks.transpose(1, 0, 2).copy(),
                'object_xy': xy, 'object_score': os_, 'object_class': oc,
                'img_shape': self.img_shape, 'total_frames': kp.shape[0]}
