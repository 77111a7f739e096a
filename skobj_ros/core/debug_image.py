"""
A picture of one window as the model sees it, for a person to trust or debug it (no ROS).

The network's input is a stack of heatmaps ``[C, T, H, W]``: one channel per
joint, then one per object class (``modality`` picks which are present).
:func:`window_image` takes the maximum over time and over the joint channels
(and, separately, the object channels), colour-maps each with
``cv2.applyColorMap`` and puts them side by side, with the top-3 labels and
scores and the window's frame count written below (``cv2.putText``).  The
recognizer publishes it as ``debug_image`` (``bgr8``) when asked to; RViz and
Foxglove show it as any camera image.
"""

from typing import Any, Dict, List, Tuple

import cv2
import numpy as np

from skobj_ros.layout import IKEA_OBJECT_CLASSES, MODALITIES, NUM_JOINTS

#: Width of each heatmap panel in pixels (two panels: the image is at least 512 wide).
PANEL_WIDTH = 256
#: Height of the text strip under the panels.
TEXT_HEIGHT = 84


def _panel(heat: Any, width: int, colormap: Any, title: Any) -> Any:
    """Return one colour-mapped panel of a [H, W] map in [0, 1], ``width`` pixels wide."""
    h, w = heat.shape
    height = max(1, int(round(width * h / max(w, 1))))
    gray = np.clip(heat * 255.0, 0, 255).astype(np.uint8)
    gray = cv2.resize(gray, (width, height), interpolation=cv2.INTER_LINEAR)
    img = cv2.applyColorMap(gray, colormap)
    cv2.putText(img, title, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                cv2.LINE_AA)
    return img


def split_channels(channels: Any, modality: str, num_joints: int = NUM_JOINTS,
                   num_object_classes: int = len(IKEA_OBJECT_CLASSES)) -> Tuple[Any, Any]:
    """Return the (joint, object) channel slices of an input with ``channels`` channels."""
    if modality not in MODALITIES:
        raise ValueError(f'modality must be one of {MODALITIES}, got {modality!r}')
    joints = num_joints if modality in ('skeleton', 'both') else 0
    objects = num_object_classes if modality in ('objects', 'both') else 0
    if joints + objects != channels:
        raise ValueError(f'{channels} channels, but modality {modality!r} has '
                         f'{joints} joint + {objects} object channels')
    return slice(0, joints), slice(joints, joints + objects)


def window_image(imgs: np.ndarray, modality: str = 'both', top: Any = (), frames: Any = None,
                 num_joints: int = NUM_JOINTS, num_object_classes: int = len(IKEA_OBJECT_CLASSES),
                 panel_width: Any = PANEL_WIDTH) -> Any:
    """
    Return the debug picture (uint8 BGR ``[h, w, 3]``) of one window's network input.

    ``imgs`` is ``[C, T, H, W]`` (a leading batch/clip axis of 1 is
    accepted); ``top`` the ``(label, score)`` pairs to write (the first
    three are); ``frames`` the window's skeleton frame count.  The image is
    ``2 * panel_width`` wide (a missing modality's panel stays black).
    """
    imgs = np.asarray(imgs, np.float32)
    while imgs.ndim > 4 and imgs.shape[0] == 1:
        imgs = imgs[0]
    if imgs.ndim != 4:
        raise ValueError(f'need imgs [C, T, H, W], got shape {imgs.shape}')
    joints, objects = split_channels(imgs.shape[0], modality, num_joints, num_object_classes)
    h, w = imgs.shape[2:]
    panels = []
    for part, colormap, title in ((joints, cv2.COLORMAP_INFERNO, 'joints'),
                                  (objects, cv2.COLORMAP_VIRIDIS, 'objects')):
        heat = (imgs[part].max(axis=(0, 1)) if part.stop > part.start
                else np.zeros((h, w), np.float32))
        panels.append(_panel(heat, panel_width, colormap, f'{title} (max over time)'))
    image = np.vstack([np.hstack(panels),
                       np.zeros((TEXT_HEIGHT, 2 * panel_width, 3), np.uint8)])
    y = panels[0].shape[0] + 20
    for i, (label, score) in enumerate(list(top)[:3]):
        cv2.putText(image, f'{i + 1}. {label}  {score:.2f}', (8, y), cv2.FONT_HERSHEY_SIMPLEX,
                    0.5, (255, 255, 255) if i == 0 else (180, 180, 180), 1, cv2.LINE_AA)
        y += 20
    if frames is not None:
        cv2.putText(image, f'{frames} frames', (2 * panel_width - 110, image.shape[0] - 10),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, (200, 200, 200), 1, cv2.LINE_AA)
    return image


def result_image(imgs: np.ndarray, meta: Any, result: Any) -> Any:
    """Return the debug picture of a window's network input ``imgs`` and its ``result``."""
    return window_image(imgs, meta.modality, top_k(result['scores']), frames=result['frames'],
                        num_joints=len(meta.joint_names),
                        num_object_classes=len(meta.object_classes))


def top_k(scores: Dict[str, float], k: int = 3) -> List[Tuple[str, float]]:
    """Return the ``k`` best ``(label, score)`` pairs of an action_result ``scores`` dict."""
    return sorted(scores.items(), key=lambda item: -item[1])[:k]
