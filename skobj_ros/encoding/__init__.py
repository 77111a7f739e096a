"""
Encoders: a window or a trimmed clip in, the network's input tensor out.

One encoder per model type, used unchanged by the node, offline bag
inference and training (:mod:`skobj_ros.encoding.pipeline` composes the transforms), built from a
checkpoint's metadata by :func:`pipeline_for` (:mod:`skobj_ros.encoding.factory`).
"""

from skobj_ros.encoding.factory import pipeline_for
from skobj_ros.encoding.geometry import Flip, PoseCompact, RandomResizedCrop, Resize
from skobj_ros.encoding.heatmaps import gaussian_heatmaps, GenerateHeatmaps, HEATMAP_EPS
from skobj_ros.encoding.pipeline import build_pipeline, Compose, encode_clip
from skobj_ros.encoding.sampling import UniformSampleFrames
from skobj_ros.encoding.selection import SelectObjects
from skobj_ros.encoding.skeleton_image import (build_skeleton_image_pipeline, coordinate_range,
                                               main_person, skeleton_image, SkeletonImage)

__all__ = ['build_pipeline', 'build_skeleton_image_pipeline', 'Compose', 'coordinate_range',
           'encode_clip', 'Flip', 'gaussian_heatmaps', 'GenerateHeatmaps', 'HEATMAP_EPS',
           'main_person', 'pipeline_for', 'PoseCompact', 'RandomResizedCrop', 'Resize',
           'SelectObjects', 'skeleton_image', 'SkeletonImage', 'UniformSampleFrames']
