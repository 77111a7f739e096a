"""
Encoders: a window or a trimmed clip in, the network's input tensor out.

One encoder per model type, used unchanged by the node, offline bag
inference and training (see :mod:`skobj_ros.encoding.pipeline`), built from a
checkpoint's metadata by :func:`pipeline_for` (:mod:`skobj_ros.encoding.factory`).
"""

from skobj_ros.encoding.factory import pipeline_for
from skobj_ros.encoding.pipeline import (build_pipeline, Compose, encode_clip, Flip,
                                         gaussian_heatmaps, GenerateHeatmaps, HEATMAP_EPS,
                                         PoseCompact, RandomResizedCrop, Resize, SelectObjects,
                                         UniformSampleFrames)

__all__ = ['build_pipeline', 'Compose', 'encode_clip', 'Flip', 'gaussian_heatmaps',
           'GenerateHeatmaps', 'HEATMAP_EPS', 'PoseCompact', 'RandomResizedCrop', 'Resize',
           'pipeline_for', 'SelectObjects', 'UniformSampleFrames']
