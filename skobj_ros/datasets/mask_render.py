"""
The synthetic cell's segmenter: detections drawn as part-shaped masks (OpenCV).

The synthetic generator reports objects as a segmenter's centers (with its
noise: jitter, misses while held, class confusions, phantoms).  For the
demo to run the method's whole chain, each of those detections is drawn
back as the part's shape, a ``cv2.fillPoly`` rectangle of the part's size
at the camera's scale centered on the detection, into a class + instance
map (``8UC2``: channel 0 = class_id + 1, channel 1 = instance id) and a
``32FC1`` score image, which ``mask_centers`` turns back into centers.
Detections are drawn in increasing score order, so where two overlap the
more confident one is on top, as an instance map can hold only one label
per pixel: the hidden part's center moves, or the part vanishes below
``min_area``, as with a real segmenter.

The maps may be smaller than the camera image (``scale``): the demo
publishes quarter-size maps (270 x 480) and ``mask_centers`` scales centers
back with ``output_width`` / ``output_height``, which keeps a frame's two
images under 1 MB.
"""

import cv2
import numpy as np

from skobj_ros.layout import IKEA_OBJECT_CLASSES

#: What each part covers in the image, meters (width, height) before the camera's scale:
#: LACK-like dimensions seen from about 45 degrees (flat boards look shorter than they are).
PART_SIZE_M = {
    'table_top': (0.55, 0.30),
    'leg': (0.05, 0.40),
    'shelf': (0.50, 0.25),
    'side_panel': (0.08, 0.40),
    'front_panel': (0.50, 0.12),
    'bottom_panel': (0.50, 0.20),
    'rear_panel': (0.50, 0.30),
}

#: Fractional bits of the polygon vertices (1/16 px): centers keep sub-pixel positions.
SHIFT = 4


def part_sizes(px_per_m, class_names=IKEA_OBJECT_CLASSES):
    """Return ``[C, 2]`` half sizes in camera pixels of each class's shape."""
    return np.array([PART_SIZE_M[name] for name in class_names], np.float64) * px_per_m / 2


def render_masks(xy, scores, class_ids, image_size, px_per_m, scale=0.25):
    """
    Draw one frame's detections; return ``(instance map [h, w, 2], scores [h, w] float32)``.

    ``xy`` ``[K, 2]`` camera pixels, ``scores`` ``[K]`` (0 = padding),
    ``class_ids`` ``[K]``; ``image_size`` is the camera's ``(w, h)`` and the
    maps are ``scale`` of it.  Instance ids are 1..K in drawing order.
    """
    w, h = (max(1, int(round(v * scale))) for v in image_size)
    valid = np.flatnonzero(np.asarray(scores) > 0)
    # 8UC2 holds instance ids up to 255; a (rare) busier frame needs 16UC2.
    pixels = np.zeros((h, w, 2), np.uint8 if valid.size < 256 else np.uint16)
    score_img = np.zeros((h, w), np.float32)
    if not valid.size:
        return pixels, score_img
    half = part_sizes(px_per_m)[np.asarray(class_ids)[valid]] * scale
    # Pixel centers aligned: camera x maps to (x + 0.5) * scale - 0.5 in the map.
    center = (np.asarray(xy, np.float64)[valid] + 0.5) * scale - 0.5
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], np.float64)
    polys = np.round((center[:, None] + corners[None] * half[:, None])
                     * (1 << SHIFT)).astype(np.int32)  # [K, 4, 2]
    order = np.argsort(np.asarray(scores)[valid], kind='stable')
    for rank, i in enumerate(order):
        cls = int(np.asarray(class_ids)[valid[i]])
        cv2.fillPoly(pixels, [polys[i]], (cls + 1, rank + 1), lineType=cv2.LINE_8, shift=SHIFT)
        cv2.fillPoly(score_img, [polys[i]], float(np.asarray(scores)[valid[i]]),
                     lineType=cv2.LINE_8, shift=SHIFT)
    return pixels, score_img
