"""
Instance segmentation masks -> object centers, the method's object input (no ROS).

The paper's objects are a segmenter's masks reduced to one point each, the
mask's center of mass.  This module decodes ``sensor_msgs/Image`` masks (any
object with the message's attributes: rclpy messages and ``rosbags``-decoded
ones both work), splits them into instances and returns one center, score
and class id per instance, ready for :func:`skobj_ros.messages.clouds.objects_to_cloud`.

Two encoding families (see README, "Objects from masks"):

* a *class map* (``mono8``, ``8UC1``, ``mono16``, ``16UC1``): pixel =
  class_id + 1, 0 = background.  Instances are the 8-connected components of
  each class, so two touching parts of one class are one instance;
* a *class + instance map* (``8UC2``, ``16UC2``): channel 0 = class_id + 1
  (0 = background), channel 1 = instance id.  Every distinct (class,
  instance) pair is one instance, touching or not.

Centers are pixel centers of mass (``cv2.moments``: m10 / m00, m01 / m00) in
the pixel-index convention (pixel ``(row, col)`` is the point ``x = col,
y = row``).  From a mask downscaled from the camera image, ``output_size``
maps them back with pixel centers aligned: ``x_out = (x + 0.5) * W_out / W -
0.5``.

Speed (1920x1080, 7 classes, 10 instances, one core, bench key
``mask_centers_ms``): work is per class on what the class occupies.  One
``cv2.compare`` per class finds its pixels, ``cv2.findContours`` (fast) finds
its components' outer borders and their bounding boxes; a component whose box
meets no other box of its class is measured directly on its box, and only a
cluster of overlapping boxes (interleaved shapes, a part inside another's
hole) goes through ``cv2.connectedComponentsWithStats`` on the cluster's box.
The full-frame connected-components pass this avoids costs 4-18 ms alone.

Decoding the messages (encodings, step, byte order, the score image's
range) is :mod:`skobj_ros.messages.images`; a message that cannot be read is
rejected whole with its :class:`~skobj_ros.messages.errors.ImageError`.
"""

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple

import cv2
import numpy as np

from skobj_ros.messages.errors import ImageError
from skobj_ros.messages.images import decode_image, decode_scores

#: More overlapping component boxes than this in one class: one labelling pass on their
#: union instead of grouping them pairwise (salt noise would make the grouping quadratic).
_MAX_GROUPED = 64


# -- centers of mass ------------------------------------------------------------------------------
def center_of_mass(mask: np.ndarray, origin: Tuple[float, float] = (0, 0)
                   ) -> Optional[Tuple[float, float, float]]:
    """
    Return ``(x, y, area)`` of a binary mask's pixels (``cv2.moments``), or None if empty.

    ``mask`` is any 2-D array, nonzero = inside; ``origin`` is the pixel
    position of ``mask[0, 0]`` in the full image (for crops).
    """
    m = cv2.moments(_binary(mask), binaryImage=True)
    if m['m00'] <= 0:
        return None
    return (m['m10'] / m['m00'] + origin[0], m['m01'] / m['m00'] + origin[1], m['m00'])


def _binary(mask: np.ndarray) -> Any:
    mask = np.asarray(mask)
    if mask.dtype != np.uint8:
        mask = (mask != 0).view(np.uint8)
    return np.ascontiguousarray(mask)


# -- instances ------------------------------------------------------------------------------------
@dataclass
class Instances:
    """The instances found in one mask, ready for ``objects_to_cloud``."""

    xy: np.ndarray  # [N, 2] float64 centers in output pixels
    scores: np.ndarray  # [N] float32
    class_ids: np.ndarray  # [N] int64
    areas: np.ndarray  # [N] int64 mask pixels
    dropped: dict = field(default_factory=dict)  # reason -> instances dropped ('small', ...)

    def __len__(self) -> Any:
        return len(self.class_ids)


@dataclass
class MaskSettings:
    """What :func:`find_instances` keeps and how it scales; the node's parameters."""

    num_classes: int = 7
    keep_classes: tuple = ()  # class ids to keep; empty = every class
    min_area: int = 50
    default_score: float = 1.0
    output_size: tuple = (0, 0)  # (width, height); 0 = the mask's
    max_objects: int = 256


def _boxes_overlap(boxes: np.ndarray) -> List[Any]:
    """Return the groups (index arrays) of boxes ``[N, 4]`` (x, y, w, h) connected by overlap."""
    n = len(boxes)
    x0, y0 = boxes[:, 0], boxes[:, 1]
    x1, y1 = x0 + boxes[:, 2], y0 + boxes[:, 3]
    meet = ((x0[:, None] < x1[None]) & (x0[None] < x1[:, None])
            & (y0[:, None] < y1[None]) & (y0[None] < y1[:, None]))
    group = np.arange(n)
    for _ in range(n):  # label propagation; converges in <= n rounds, n <= _MAX_GROUPED
        new = np.where(meet, group[None], n).min(axis=1)
        if np.array_equal(new, group):
            break
        group = new
    return [np.flatnonzero(group == g) for g in np.unique(group)]


def _union(boxes: np.ndarray) -> Tuple[Any, Any, Any, Any]:
    x0, y0 = boxes[:, 0].min(), boxes[:, 1].min()
    x1, y1 = (boxes[:, 0] + boxes[:, 2]).max(), (boxes[:, 1] + boxes[:, 3]).max()
    return int(x0), int(y0), int(x1 - x0), int(y1 - y0)


def _outer_boxes(binary: np.ndarray, mode: int = cv2.RETR_EXTERNAL) -> Any:
    """Return the bounding boxes ``[N, 4]`` of the 8-connected components' outer borders."""
    contours, hierarchy = cv2.findContours(binary, mode, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return np.zeros((0, 4), np.int64)
    if mode == cv2.RETR_CCOMP:  # top level = outer borders (also of parts inside holes)
        contours = [c for c, h in zip(contours, hierarchy[0]) if h[3] < 0]
    return np.array([cv2.boundingRect(c) for c in contours], np.int64).reshape(-1, 4)


def _regions(foreground: Any) -> List[Any]:
    """
    Return disjoint boxes that together hold every foreground pixel, each whole blobs.

    Boxes of overlapping blobs are merged, and merged again until no two
    overlap, so a crop never holds a piece of a blob that belongs to another.
    """
    boxes = _outer_boxes(foreground)
    if len(boxes) > _MAX_GROUPED:
        return [_union(boxes)]
    while True:
        groups = _boxes_overlap(boxes)
        if len(groups) == len(boxes):
            return [tuple(int(v) for v in b) for b in boxes]
        boxes = np.array([_union(boxes[g]) for g in groups], np.int64)


def _moments(binary: np.ndarray, scores: Optional[np.ndarray]) -> Tuple[Any, Any, Any, Any]:
    """Return (m00, m10, m01, score sum) of the nonzero pixels of ``binary``."""
    m = cv2.moments(binary, binaryImage=True)
    total = None
    if scores is not None and m['m00'] > 0:
        total = cv2.mean(scores, mask=binary)[0] * m['m00']
    return m['m00'], m['m10'], m['m01'], total


def _class_components(binary: np.ndarray, scores: Optional[np.ndarray], out: Any) -> None:
    """Append (m00, m10, m01, score sum) of each 8-connected component of ``binary``."""
    boxes = _outer_boxes(binary, cv2.RETR_CCOMP)
    groups = ([np.arange(len(boxes))] if len(boxes) > _MAX_GROUPED
              else _boxes_overlap(boxes) if len(boxes) > 1 else [np.arange(len(boxes))])
    for group in groups:
        if not len(group):
            continue
        x, y, w, h = _union(boxes[group])
        crop = binary[y:y + h, x:x + w]
        sc = None if scores is None else scores[y:y + h, x:x + w]
        if len(group) == 1:  # one component alone in its box
            m00, m10, m01, total = _moments(crop, sc)
            out.append((m00, m10 + x * m00, m01 + y * m00, total))
            continue
        # Interleaved components, or one inside another's hole: label the cluster's box.
        n, labels, stats, centroids = cv2.connectedComponentsWithStatsWithAlgorithm(
            crop, 8, cv2.CV_32S, cv2.CCL_BBDT)
        for k in range(1, n):
            m00 = float(stats[k, cv2.CC_STAT_AREA])
            total = None
            if sc is not None:
                bx, by, bw, bh = (int(v) for v in stats[k, :4])
                sub = cv2.compare(labels[by:by + bh, bx:bx + bw], k, cv2.CMP_EQ)
                total = cv2.mean(sc[by:by + bh, bx:bx + bw], mask=sub)[0] * m00
            # The centroid is sum(x) / area, i.e. m10 / m00.
            out.append((m00, (centroids[k, 0] + x) * m00, (centroids[k, 1] + y) * m00, total))


def _foreground(pixels: np.ndarray) -> Any:
    """
    Return the nonzero pixels of a class or class + instance map as an 8-bit mask.

    A two-channel map is viewed as one wider integer per pixel (no channel
    copy: splitting a full-HD map costs ~2 ms a channel); a pixel with class
    0 but a nonzero instance id only widens a crop, where channel 0 decides.
    """
    if pixels.ndim == 2:
        return cv2.compare(pixels, 0, cv2.CMP_NE)
    wide = np.ascontiguousarray(pixels).view(np.uint16 if pixels.dtype == np.uint8
                                             else np.int32)[..., 0]
    return cv2.compare(wide, 0, cv2.CMP_NE)


def _find(pixels: np.ndarray, scores: Optional[np.ndarray], class_ids: Any, num_classes: int,
          dropped: Any) -> Any:
    """Return ``{key: [m00, m10, m01, score sum, class_id]}`` over every region of the mask."""
    found: Dict[Tuple[int, ...], List[Any]] = {}
    wanted = np.zeros(num_classes + 1, bool)
    wanted[np.asarray(class_ids, np.int64) + 1] = True
    for x, y, w, h in _regions(_foreground(pixels)):
        if pixels.ndim == 3:
            cls = np.ascontiguousarray(pixels[y:y + h, x:x + w, 0])
            instances = np.ascontiguousarray(pixels[y:y + h, x:x + w, 1])
        else:
            cls, instances = pixels[y:y + h, x:x + w], None
        sc = None if scores is None else scores[y:y + h, x:x + w]
        counts = np.bincount(cls.ravel(), minlength=num_classes + 1)
        unknown = int(counts[num_classes + 1:].sum())
        if unknown:
            dropped['unknown_class_pixels'] = dropped.get('unknown_class_pixels', 0) + unknown
        filtered = int(counts[1:num_classes + 1][~wanted[1:]].sum())
        if filtered:
            dropped['filtered_class_pixels'] = dropped.get('filtered_class_pixels', 0) + filtered
        for value in np.flatnonzero(counts[:num_classes + 1] * wanted):
            binary = cv2.compare(cls, int(value), cv2.CMP_EQ)
            if instances is None:
                local: List[Any] = []
                _class_components(binary, sc, local)
                for i, (m00, m10, m01, total) in enumerate(local):
                    found[(x, y, int(value), i)] = [m00, m10 + x * m00, m01 + y * m00, total,
                                                    int(value) - 1]
                continue
            ids = instances
            for k in np.flatnonzero(np.bincount(ids[binary > 0])):
                sub = cv2.bitwise_and(binary, cv2.compare(ids, int(k), cv2.CMP_EQ))
                bx, by, bw, bh = cv2.boundingRect(sub)
                m00, m10, m01, total = _moments(
                    sub[by:by + bh, bx:bx + bw],
                    None if sc is None else sc[by:by + bh, bx:bx + bw])
                # One instance may lie in several regions (split by an occluder): sum moments.
                acc = found.setdefault((int(value), int(k)), [0.0, 0.0, 0.0, None, int(value) - 1])
                acc[0] += m00
                acc[1] += m10 + (x + bx) * m00
                acc[2] += m01 + (y + by) * m00
                if total is not None:
                    acc[3] = (acc[3] or 0.0) + total
    return found


def find_instances(pixels: np.ndarray, settings: Any, scores: Optional[np.ndarray] = None) -> Any:
    """
    Return the :class:`Instances` of a decoded mask (see ``messages.images.decode_image``).

    ``pixels`` is ``[H, W]`` (class map) or ``[H, W, 2]`` (class + instance
    map); ``scores`` an optional float32 ``[H, W]`` score image of the same
    size (an instance's score is the mean of its pixels, else
    ``settings.default_score``).  Instances smaller than ``min_area`` pixels
    and classes not kept are dropped and counted; pixel values above
    ``num_classes`` are classes this node does not know (counted as
    ``'class'``, found by one comparison).  At most ``max_objects`` are kept,
    highest score and largest first.
    """
    h, w = pixels.shape[:2]
    if scores is not None and scores.shape != (h, w):
        raise ImageError('mask_scores', 'width x height', f'{scores.shape[1]}x{scores.shape[0]}',
                         'size', f'must match the mask ({w}x{h})')
    keep = set(settings.keep_classes) if settings.keep_classes else None
    class_ids = [c for c in range(settings.num_classes) if keep is None or c in keep]
    dropped: Dict[str, int] = {}
    found = _find(pixels, scores, class_ids, settings.num_classes, dropped)
    arr = np.array([v[:3] + [v[4]] for v in found.values()], np.float64).reshape(-1, 4)
    score = np.array([settings.default_score if v[3] is None else v[3] / v[0]
                      for v in found.values()], np.float64)
    big = arr[:, 0] >= settings.min_area
    if (~big).any():
        dropped['small'] = int((~big).sum())
    arr, score = arr[big], score[big]
    order = np.lexsort((-arr[:, 0], -score))
    if len(order) > settings.max_objects:
        dropped['too_many'] = len(order) - settings.max_objects
        order = order[:settings.max_objects]
    arr, score = arr[order], score[order]
    xy = arr[:, 1:3] / arr[:, :1]
    out_w, out_h = settings.output_size
    if out_w or out_h:
        xy = (xy + 0.5) * ((out_w or w) / w, (out_h or h) / h) - 0.5
    return Instances(xy=xy, scores=np.clip(score, 0.0, 1.0).astype(np.float32),
                     class_ids=arr[:, 3].astype(np.int64), areas=arr[:, 0].astype(np.int64),
                     dropped=dropped)


def mask_to_instances(msg: Any, settings: Any, score_msg: Any = None) -> Any:
    """Decode a mask message (and its score image) and return its :class:`Instances`."""
    pixels = decode_image(msg)
    scores = None if score_msg is None else decode_scores(score_msg)
    return find_instances(pixels, settings, scores)


# -- pairing masks with score images --------------------------------------------------------------
class ScorePairer:
    """
    Pairs each mask with the score image of exactly its stamp, in either arrival order.

    A mask waits at most ``timeout_sec`` (node steady clock) for its score
    image while a score stream exists, then goes out with the default score;
    a score image whose mask never came is dropped after as long. At most
    ``size`` of each are held, so a stream of one kind alone cannot grow it.
    """

    def __init__(self, timeout_sec: float = 0.2, size: Any = 8) -> None:
        self.timeout_sec = float(timeout_sec)
        self.size = int(size)
        self._masks: Dict[Any, Any] = {}  # stamp key -> (item, arrival)
        self._scores: Dict[Any, Any] = {}
        self.unpaired = {'no_scores': 0, 'no_mask': 0}

    def _hold(self, table: Any, key: str, item: Any, now: float, reason: str) -> List[Any]:
        table[key] = (item, now)
        while len(table) > self.size:
            oldest = min(table, key=lambda k: table[k][1])
            out = table.pop(oldest)
            if table is self._masks:
                return [(out[0], None)]
            self.unpaired[reason] += 1
        return []

    def add_mask(self, key: str, item: Any, now: float, wait: float = True) -> Any:
        """Return the (mask, scores or None) pairs ready now; ``wait``: a score stream exists."""
        if key in self._scores:
            return [(item, self._scores.pop(key)[0])]
        if not wait:
            return [(item, None)]
        ready = self._hold(self._masks, key, item, now, 'no_scores')
        self.unpaired['no_scores'] += len(ready)
        return ready

    def add_scores(self, key: str, item: Any, now: float) -> List[Any]:
        """Return the (mask, scores) pair this score image completes, if its mask is waiting."""
        if key in self._masks:
            return [(self._masks.pop(key)[0], item)]
        self._hold(self._scores, key, item, now, 'no_mask')
        return []

    def expire(self, now: float) -> Any:
        """Return the masks that waited too long, with None scores; drop stale score images."""
        ready = []
        for table, reason in ((self._masks, 'no_scores'), (self._scores, 'no_mask')):
            for key in [k for k, (_, t) in table.items() if now - t > self.timeout_sec]:
                item = table.pop(key)[0]
                self.unpaired[reason] += 1
                if table is self._masks:
                    ready.append((item, None))
        return ready

    def waiting(self) -> Any:
        """Return how many masks wait for their score image."""
        return len(self._masks)


def pair_key(msg: Any) -> Tuple[Any, Any]:
    """Return the exact stamp a mask and its score image share (the pairing key)."""
    return int(msg.header.stamp.sec), int(msg.header.stamp.nanosec)


class MaskPeriod:
    """
    The period masks arrive at (smoothed) and the time since the last one.

    The period is the time budget per mask: processing slower than it
    queues masks (``/diagnostics`` warns).  A gap of 5 s or more (the
    segmenter paused) or none at all does not enter the average.
    """

    def __init__(self) -> None:
        self.last: Optional[float] = None  # steady time of the last mask
        self.period: Optional[float] = None  # smoothed seconds between masks

    def add(self, now: float) -> None:
        """Record a mask arriving at steady time ``now``."""
        if self.last is not None and 0.0 < now - self.last < 5.0:
            gap = now - self.last
            self.period = gap if self.period is None else 0.9 * self.period + 0.1 * gap
        self.last = now

    def age(self, now: float) -> Any:
        """Return seconds since the last mask, or None before the first."""
        return None if self.last is None else now - self.last

    def budget_ms(self) -> Any:
        """Return the smoothed period in milliseconds, or None before two masks."""
        return None if self.period is None else 1e3 * self.period
