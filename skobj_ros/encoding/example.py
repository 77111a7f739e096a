"""
A canned, realistic window: what ``auto`` times its engines on and ``export-onnx`` checks with.

The engines' speed depends on what a window holds, not only on its shape:
PC3D's sparse stem (:mod:`skobj_ros.backends.sparse_stem`) costs in
proportion to the nonzero inputs, so a window of zeros would rank the
candidates wrongly.  :func:`example_clip` is one fixed window of a worker at
a station, written out here so that the online node never loads the
synthetic data generator (``skobj_ros.datasets``) to time its engines: a
COCO-17 pose at 1920 x 1080 swaying slightly and reaching with the right
hand over :data:`FRAMES` frames (25 fps, about the node's 1.5 s window),
per-joint scores as a pose estimator reports them (legs lower), and five
furniture parts near the hands (a leg held in the right hand, two legs, the
table top and a shelf on the table).  Every number is a formula or a
constant; nothing is drawn.

:func:`example_window` encodes it through the checkpoint's own encoder
(:func:`~skobj_ros.encoding.factory.pipeline_for`), so its density follows
the model's settings.  Measured against the synthetic test clip that timed
the engines before (``synth.generate_dataset(0, 1, seed=0)``, test clips
2.6-5.3 % nonzero): the bundled PC3D (24 x 16 x 24 x 24) 3.4 % nonzero here
against 3.3 % there, the paper-size PC3D (24 x 48 x 56 x 56) 0.61 %
against 0.59 % (``most_relevant`` 0.56 / 0.54 %), so both take the sparse
stem alike.  The 2D-CNN's skeleton image is dense either way.
"""

from typing import Any, Dict

import numpy as np
from skobj_ros.encoding.factory import pipeline_for

#: Frames of the canned window (25 fps: 1.6 s, about the node's default 1.5 s window).
FRAMES = 40
#: The camera image the pose is placed in, ``(height, width)``.
IMG_SHAPE = (1080, 1920)

#: The worker's COCO-17 pose in the first frame, pixels (a side view at a table).
POSE = np.array([
    [842, 305], [834, 306], [843, 304], [797, 296], [801, 298],    # nose, eyes, ears
    [769, 360], [833, 345],                                        # shoulders
    [751, 465], [821, 465],                                        # elbows
    [816, 536], [868, 524],                                        # wrists
    [781, 570], [800, 576],                                        # hips
    [870, 663], [896, 709],                                        # knees
    [808, 818], [811, 859],                                        # ankles
], np.float32)
#: Per-joint scores as a 2D pose estimator reports them: the face and arms sure, legs less.
SCORES = np.array([0.92, 0.90, 0.90, 0.82, 0.85, 0.96, 0.95, 0.90, 0.86,
                   0.78, 0.74, 0.76, 0.88, 0.62, 0.70, 0.50, 0.52], np.float32)
#: How far each joint follows the right hand's reach (right arm fully, the torso a little).
REACH = np.array([0.15, 0.15, 0.15, 0.1, 0.1, 0.1, 0.3, 0.05, 0.6,
                  0.05, 1.0, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0], np.float32)
#: The right hand's reach at its farthest, pixels (toward the parts on the table).
REACH_XY = np.array([95.0, 60.0], np.float32)

#: Parts near the hands: ``(class id, x, y, score)``; class ids index IKEA ASM's classes
#: (0 table_top, 1 leg, 2 shelf).  The first is held: it moves with the right wrist.
PARTS = (
    (1, 18.0, 22.0, 0.93),      # a leg in the right hand (offset from the wrist)
    (1, 960.0, 699.0, 0.90),    # a leg on the table
    (1, 1021.0, 643.0, 0.85),   # another leg, farther
    (0, 1127.0, 840.0, 0.95),   # the table top
    (2, 863.0, 766.0, 0.88),    # a shelf
)


def example_clip(num_joints: int = 17, num_object_classes: int = 7) -> Dict[str, Any]:
    """
    Return the canned window as a clip dict (the layout ``frames_to_clip`` gives a node).

    ``keypoint [1, T, V, 2]``, ``keypoint_score [1, T, V]``, ``object_xy
    [T, K, 2]``, ``object_score [T, K]``, ``object_class [T, K]``,
    ``img_shape`` and ``total_frames``.  A joint set other than COCO-17 gets
    the pose's joints in turn (a timing window needs the density, not the
    names); class ids beyond ``num_object_classes`` wrap, and with none the
    window has no objects.
    """
    t = np.arange(FRAMES, dtype=np.float32)[:, None]                      # [T, 1]
    joints = np.arange(num_joints) % len(POSE)
    reach = 0.5 - 0.5 * np.cos(2 * np.pi * t / (FRAMES - 1))              # 0 -> 1 -> 0
    sway = np.concatenate([4.0 * np.sin(2 * np.pi * t / FRAMES),
                           1.5 * np.sin(4 * np.pi * t / FRAMES)], axis=1)  # [T, 2]
    # A pose estimator's jitter, as a fixed pattern (about 1.5 px): no random draw.
    phase = 2.3 * t[:, :, None] + 0.7 * np.arange(num_joints)[None, :, None] \
        + np.array([0.0, 1.9], np.float32)
    jitter = 1.5 * np.sin(phase)
    keypoint = (POSE[joints][None] + reach[:, :, None] * REACH[joints][None, :, None]
                * REACH_XY + sway[:, None, :] + jitter)                    # [T, V, 2]
    score = np.broadcast_to(SCORES[joints], (FRAMES, num_joints))
    score = score - 0.03 * (1 + np.sin(1.7 * t + np.arange(num_joints)))  # flicker
    parts = PARTS if num_object_classes > 0 else ()
    object_xy = np.zeros((FRAMES, len(parts), 2), np.float32)
    object_score = np.zeros((FRAMES, len(parts)), np.float32)
    object_class = np.zeros((FRAMES, len(parts)), np.int64)
    for k, (cls, x, y, s) in enumerate(parts):
        held = k == 0 and num_joints > 10
        object_xy[:, k] = keypoint[:, 10] + (x, y) if held else (x, y) + 0.3 * sway
        object_score[:, k] = s - 0.02 * (1 + np.sin(1.3 * t[:, 0] + k))
        object_class[:, k] = cls % max(1, num_object_classes)
    return {
        'keypoint': keypoint[None].astype(np.float32),
        'keypoint_score': score[None].astype(np.float32),
        'object_xy': object_xy, 'object_score': object_score, 'object_class': object_class,
        'img_shape': IMG_SHAPE, 'total_frames': FRAMES,
    }


def example_window(meta: Any) -> np.ndarray:
    """Return the canned window encoded for a checkpoint's ``meta`` (its network input)."""
    clip = example_clip(len(meta.joint_names), len(meta.object_classes))
    return pipeline_for(meta)(clip)['imgs']
