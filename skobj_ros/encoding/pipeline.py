"""
Turn a clip dict of skeletons and object centers into PoseConv3D heatmap volumes.

This is the only encoder of the package: the recognizer node, offline bag
inference and training all call it, so a model always sees the input it was
trained on.  The semantics follow PYSKL's PoseConv3D pipeline
(UniformSampleFrames -> PoseCompact -> Resize -> [RandomResizedCrop -> Resize
-> Flip] -> GeneratePoseTarget) extended by the paper's object channels: the
center of every object instance is drawn like a joint into one heatmap per
object class, with its confidence as the peak.

The transforms live one kind to a module, as PYSKL's ``pipelines/`` folder
has them: :mod:`.sampling` (which frames), :mod:`.selection` (which joints
and objects), :mod:`.geometry` (crop, resize, flip), :mod:`.heatmaps` (the
volume), with the clip readers they share in :mod:`.clips`; this module
composes them.  Every transform is a small callable over the clip dict (``keypoint``
``[M, T, V, 2]``, ``keypoint_score`` ``[M, T, V]``, ``object_xy`` ``[T, K, 2]``,
``object_score`` and ``object_class`` ``[T, K]``, ``img_shape``,
``total_frames``).  A transform returns a new dict and never writes into the
arrays it was given, because the sliding window hands the same arrays out
again for the next, overlapping clip; arrays a transform does not change are
passed on as they are.  Randomness comes only from generators owned by the
transforms (never numpy's global RNG), so test mode is deterministic and
training can be seeded.
"""

from typing import Any, Dict

import numpy as np

from skobj_ros.encoding.clips import as_rng, check_shape
from skobj_ros.encoding.geometry import Flip, PoseCompact, RandomResizedCrop, Resize
from skobj_ros.encoding.heatmaps import GenerateHeatmaps
from skobj_ros.encoding.sampling import UniformSampleFrames
from skobj_ros.encoding.selection import SelectObjects
from skobj_ros.layout import IKEA_OBJECT_CLASSES, MODALITIES, NUM_JOINTS

#: PYSKL trains on a random crop of a 64-pixel resize and feeds 56 pixels.
_TRAIN_UPSCALE = 64.0 / 56.0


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
    size = check_shape(size)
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
