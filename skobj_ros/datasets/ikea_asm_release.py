"""
Readers for the files of the IKEA ASM release, checked as they are read.

IKEA ASM cannot be downloaded here, so every layout fact below comes from the
release's documentation and the official code (IkeaASM/IKEA_ASM_Dataset);
docs/ikea-asm.md names the file and function each one was taken from.
Every reader raises :class:`ReleaseError` with one line
naming the file and what is wrong, so the importer can stop before it writes
anything.

Layout (``ROOT`` is the release folder)::

    ROOT/indexing_files/atomic_action_list.txt      one action name a line
    ROOT/indexing_files/train_cross_env.txt         one <Furniture>/<scan> a line
    ROOT/indexing_files/test_cross_env.txt
    ROOT/gt_segments.json                            ActivityNet-style segments
    ROOT/<Furniture>/<scan>/<dev1|dev2|dev3>/predictions/pose2d/keypoint_rcnn/
        scan_video_<frame:012d>_keypoints.json       2D poses, one file a frame
    ROOT/Final_Annotations_Segmentation_Tracking/<train|test>/<Furniture>/<scan>/dev3/
        all_gt_coco_format.json                      object masks, top view only
"""

import json
import math
import os
from pathlib import Path
import re

import numpy as np

# The official loader's active-person rule lives in the core, shared with the online window.
from skobj_ros.core.persons import active_person, MIN_BOX_AREA, person_boxes  # noqa: F401
from skobj_ros.errors import one_line
from skobj_ros.layout import IKEA_OBJECT_CLASSES, NUM_JOINTS

#: Camera folders of a scan; ``dev3`` is the top view, the only one with object masks.
VIEWS = ('dev1', 'dev2', 'dev3')
TOP_VIEW = 'dev3'
#: Kinect V2 color frames, (height, width).
IMG_SHAPE = (1080, 1920)
#: Frame rate of the release's videos (docs/ikea-asm.md says how it was found).
FPS = 25.0
#: Pose folder under ``<view>/predictions/pose2d/`` read by the official pose loader.
POSE_SUBDIR = 'keypoint_rcnn'
INDEX_DIR = 'indexing_files'
ACTION_LIST = 'atomic_action_list.txt'
TRAIN_FILE = 'train_cross_env.txt'
TEST_FILE = 'test_cross_env.txt'
SEGMENTS_FILE = 'gt_segments.json'
OBJECT_GT_DIR = 'Final_Annotations_Segmentation_Tracking'
OBJECT_GT_FILE = 'all_gt_coco_format.json'
#: How a raw Keypoint R-CNN keypoint score becomes a confidence in [0, 1].
SCORE_MAPS = ('logistic', 'clip')
#: Segment end conventions: the release's writer makes ends inclusive.
SEGMENT_ENDS = ('inclusive', 'exclusive')

_POSE_NAME = re.compile(r'^scan_video_(\d{12})_keypoints\.json$')
_FRAME_DIGITS = re.compile(r'(\d+)\D*$')


class ReleaseError(ValueError):
    """A release file is missing or malformed; ``str(e)`` is one line for users."""


def read_json(path, what):
    """Return a parsed JSON file; a missing or malformed file is a ReleaseError naming it."""
    path = Path(path)
    if not path.is_file():
        raise ReleaseError(f'missing file: {path} ({what})')
    try:
        with open(path, 'rb') as f:
            return json.load(f)
    except json.JSONDecodeError as exc:
        raise ReleaseError(f'malformed json: {path}: {exc.msg} at line {exc.lineno} '
                           f'column {exc.colno}') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ReleaseError(f'cannot read {path}: {one_line(exc)}') from None


def read_lines(path, what):
    """Return the non-empty, stripped lines of a text file (index files)."""
    path = Path(path)
    if not path.is_file():
        raise ReleaseError(f'missing file: {path} ({what})')
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as exc:
        raise ReleaseError(f'cannot read {path}: {one_line(exc)}') from None
    return [line.strip() for line in text.splitlines() if line.strip()]


def check_root(root):
    """Raise unless ``root`` is a folder with the release's ``indexing_files``."""
    root = Path(root)
    if not root.is_dir():
        raise ReleaseError(f'missing folder: {root} (the IKEA ASM release root)')
    if not (root / INDEX_DIR).is_dir():
        raise ReleaseError(f'missing folder: {root / INDEX_DIR} (is {root} the IKEA ASM '
                           'release root?)')
    return root


def read_classes(root, action_list=ACTION_LIST):
    """
    Return the class names as the official loader builds them: sorted, ``NA`` inserted at 0.

    (IKEAActionDataset.__init__: ``action_list.sort(); action_list.insert(0, "NA")``.)
    """
    path = Path(root) / INDEX_DIR / action_list
    names = read_lines(path, 'one atomic action name a line')
    if not names:
        raise ReleaseError(f'{path}: no action names')
    seen = set()
    for name in names:
        if name in seen:
            raise ReleaseError(f'{path}: action {name!r} listed twice')
        if name == 'NA':
            raise ReleaseError(f'{path}: lists "NA", which the loader adds itself as class 0')
        seen.add(name)
    return ('NA',) + tuple(sorted(names))


def read_splits(root, train_file=TRAIN_FILE, test_file=TEST_FILE):
    """Return ``{'train': [scan, ...], 'test': [...]}`` (``<Furniture>/<scan>``, file order)."""
    splits = {}
    for name, file in (('train', train_file), ('test', test_file)):
        path = Path(root) / INDEX_DIR / file
        scans = [s.strip('/') for s in read_lines(path, 'one <Furniture>/<scan> a line')]
        for scan in scans:
            if scan.count('/') != 1:
                raise ReleaseError(f'{path}: {scan!r} is not <Furniture>/<scan>')
        if len(set(scans)) != len(scans):
            dup = next(s for s in scans if scans.count(s) > 1)
            raise ReleaseError(f'{path}: scan {dup} listed twice')
        splits[name] = scans
    both = set(splits['train']) & set(splits['test'])
    if both:
        raise ReleaseError(f'scan {sorted(both)[0]} is in both {train_file} and {test_file}')
    return splits


def _frame_index(value, path, scan, k, which):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value) or value != int(value):
        raise ReleaseError(f'{path}: {scan} segment {k}: {which} {value!r} is not a frame index')
    return int(value)


def read_segments(path, classes, end=SEGMENT_ENDS[0]):
    """
    Return ``{scan: [(start, end, label), ...]}`` with inclusive frame indices, file order.

    ``end`` says how the file's second number is meant: ``inclusive`` (what
    the release's writer produces: utils.find_label_segments_and_scores gives
    the first and last frame of each run) or ``exclusive``.  A label that is
    not one of ``classes`` is an error.  Also returns each scan's ``subset``.
    """
    if end not in SEGMENT_ENDS:
        raise ValueError(f'end must be one of {SEGMENT_ENDS}, got {end!r}')
    data = read_json(path, 'action segments')
    if not isinstance(data, dict) or not isinstance(data.get('database'), dict):
        raise ReleaseError(f'{path}: no "database" object (ActivityNet layout expected)')
    known = set(classes)
    out, subsets = {}, {}
    for scan, entry in data['database'].items():
        if not isinstance(entry, dict) or not isinstance(entry.get('annotation'), list):
            raise ReleaseError(f'{path}: {scan}: no "annotation" list')
        segments = []
        for k, seg in enumerate(entry['annotation']):
            if not isinstance(seg, dict) or 'label' not in seg or \
                    not isinstance(seg.get('segment'), (list, tuple)) or len(seg['segment']) != 2:
                raise ReleaseError(f'{path}: {scan} segment {k}: needs "label" and '
                                   '"segment": [start, end]')
            label = seg['label']
            if not isinstance(label, str) or label not in known:
                raise ReleaseError(f'{path}: {scan} segment {k}: unknown label {label!r} (not '
                                   f'in {ACTION_LIST} or "NA")')
            start = _frame_index(seg['segment'][0], path, scan, k, 'start')
            stop = _frame_index(seg['segment'][1], path, scan, k, 'end')
            last = stop if end == 'inclusive' else stop - 1
            if start < 0 or last < start:
                raise ReleaseError(f'{path}: {scan} segment {k}: [{start}, {stop}] is empty or '
                                   f'negative ({end} end)')
            segments.append((start, last, label))
        out[scan.strip('/')] = segments
        subsets[scan.strip('/')] = entry.get('subset')
    return out, subsets


# --------------------------------------------------------------------------- poses

def pose_dir(root, scan, view, subdir=POSE_SUBDIR):
    """Return the folder holding a view's per-frame pose files."""
    return Path(root) / scan / view / 'predictions' / 'pose2d' / subdir


def pose_path(folder, frame):
    """Return the pose file of one frame (IKEAPoseActionVideoClipDataset.load_poses naming)."""
    return Path(folder) / f'scan_video_{int(frame):012d}_keypoints.json'


def list_pose_frames(folder):
    """Return the sorted frame indices that have a pose file in ``folder``."""
    try:
        names = os.listdir(folder)
    except OSError as exc:
        raise ReleaseError(f'cannot list {folder}: {one_line(exc)}') from None
    frames = [int(m.group(1)) for m in map(_POSE_NAME.match, names) if m]
    return np.array(sorted(frames), np.int64)


def _numbers(value, size, path, what):
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise ReleaseError(f'malformed pose file: {path}: {what} must be a list of {size} '
                           'numbers')
    try:
        arr = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        raise ReleaseError(f'malformed pose file: {path}: {what} holds non-numbers') from None
    if arr.shape != (size,) or not np.isfinite(arr).all():
        raise ReleaseError(f'malformed pose file: {path}: {what} holds non-finite or nested '
                           'values')
    return arr


def read_pose_file(path):
    """
    Return one frame's people: keypoints ``[P, 17, 2]``, raw scores ``[P, 17]``, boxes ``[P, 4]``.

    ``boxes`` rows are NaN for people without a ``boxes`` entry (OpenPose
    output).  The release writes a frame without detections as one all-zero
    person; it is returned as zero people.
    """
    data = read_json(path, 'pose of one frame')
    people = data.get('people') if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise ReleaseError(f'malformed pose file: {path}: no "people" list')
    kps, boxes = [], []
    for person in people:
        if not isinstance(person, dict) or 'pose_keypoints_2d' not in person:
            raise ReleaseError(f'malformed pose file: {path}: a person without '
                               '"pose_keypoints_2d"')
        kps.append(_numbers(person['pose_keypoints_2d'], 3 * NUM_JOINTS, path,
                            'pose_keypoints_2d'))
        boxes.append(_numbers(person['boxes'], 4, path, 'boxes') if 'boxes' in person
                     else np.full(4, np.nan))
    kp = np.asarray(kps, np.float64).reshape(-1, NUM_JOINTS, 3)
    box = np.asarray(boxes, np.float64).reshape(-1, 4)
    empty = ~kp.any(axis=(1, 2)) & ~np.nan_to_num(box).any(axis=1)
    kp, box = kp[~empty], box[~empty]
    return kp[..., :2], kp[..., 2], box


def map_scores(raw, how=SCORE_MAPS[0]):
    """
    Return keypoint confidences in [0, 1] from the raw scores of a pose file.

    Keypoint R-CNN writes the heatmap logit at each keypoint's peak, not a
    probability (often negative, often above 1).  ``logistic`` maps it by
    ``1 / (1 + exp(-s))``: monotonic, 0.5 at logit 0, so the ranking of
    joints is kept and every value is a valid cloud score.  ``clip`` keeps
    values already in [0, 1] (OpenPose confidences) and clips the rest.
    """
    raw = np.asarray(raw, np.float64)
    if how == 'logistic':
        out = 0.5 * (1.0 + np.tanh(0.5 * raw))  # the logistic, without overflow
    elif how == 'clip':
        out = np.clip(raw, 0.0, 1.0)
    else:
        raise ValueError(f'score map must be one of {SCORE_MAPS}, got {how!r}')
    return out.astype(np.float32)


# --------------------------------------------------------------------------- objects

def object_gt_path(root, scan, split):
    """Return the ground-truth object file of a scan (looked up under ``split`` first)."""
    base = Path(root) / OBJECT_GT_DIR
    first = 'train' if split == 'train' else 'test'
    for sub in (first, 'test' if first == 'train' else 'train'):
        path = base / sub / scan / TOP_VIEW / OBJECT_GT_FILE
        if path.is_file():
            return path
    return base / first / scan / TOP_VIEW / OBJECT_GT_FILE


#: Pixels a mask is rasterized with at most: small masks are supersampled up to this.
RASTER_PIXELS = 1 << 18
MAX_SUPERSAMPLE = 8


def polygon_center(polygons, img_shape=IMG_SHAPE, shift=4):
    """
    Return the center of mass ``(x, y)`` of a mask given as COCO polygons, or None if empty.

    The polygons (flat ``[x0, y0, x1, y1, ...]`` lists, several for one
    object) are rasterized with ``cv2.fillPoly`` inside the image, each on
    its own so that several polygons make their union (COCO's meaning; one
    fillPoly call would cut the overlaps out), and the mask's first image
    moments give the center.  OpenCV fills the boundary pixels too, which grows the
    mask by half a pixel all round and pulls the center toward thin parts;
    so only the polygons' bounding box is rasterized, supersampled by up to
    8x while it stays under :data:`RASTER_PIXELS`, which keeps that pull
    well under a pixel (thin parts are small, so they get the most samples).
    """
    import cv2
    height, width = img_shape
    pts = []
    for poly in polygons:
        arr = np.asarray(poly, np.float64).reshape(-1)
        if arr.size >= 6 and arr.size % 2 == 0 and np.isfinite(arr).all():
            pts.append(arr.reshape(-1, 2))
    if not pts:
        return None
    every = np.concatenate(pts)
    x0, y0 = np.maximum(np.floor(every.min(0)).astype(np.int64), 0)
    x1 = min(int(np.ceil(every[:, 0].max())), width - 1)
    y1 = min(int(np.ceil(every[:, 1].max())), height - 1)
    if x1 < x0 or y1 < y0:
        return None
    box_w, box_h = x1 - x0 + 1, y1 - y0 + 1
    sample = int(np.clip(np.sqrt(RASTER_PIXELS / (box_w * box_h)), 1, MAX_SUPERSAMPLE))
    mask = np.zeros((box_h * sample, box_w * sample), np.uint8)
    scale = float(sample * (1 << shift))
    for p in pts:
        q = np.round((p - (x0, y0)) * scale).astype(np.int32)
        cv2.fillPoly(mask, [q], 1, lineType=cv2.LINE_8, shift=shift)
    # Clip to the image: samples beyond its last row / column are not pixels of the mask.
    mask[(height - y0) * sample:, :] = 0
    mask[:, (width - x0) * sample:] = 0
    # The first image moments, from the column and row sums (cv2.moments is 8x slower here).
    cols = cv2.reduce(mask, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel().astype(np.float64)
    rows = cv2.reduce(mask, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel().astype(np.float64)
    m00 = cols.sum()
    if m00 <= 0:
        return None
    m10 = cols @ np.arange(cols.size)
    m01 = rows @ np.arange(rows.size)
    return x0 + m10 / m00 / sample, y0 + m01 / m00 / sample


def frame_of_file_name(name):
    """Return the frame index a COCO ``file_name`` ends in (``.../images/000123.jpg`` -> 123)."""
    stem = str(name).replace('\\', '/').rsplit('/', 1)[-1]
    match = _FRAME_DIGITS.search(stem.rsplit('.', 1)[0] if '.' in stem else stem)
    return int(match.group(1)) if match else None


def read_coco_objects(path, img_shape=IMG_SHAPE, stats=None):
    """
    Return ``{frame: (xy [K, 2], score [K], class [K])}`` from a COCO instance file.

    Ground truth (no ``score``: 1.0) and segmenter output (``score`` in
    [0, 1]) alike; ``category_id`` 1..7 becomes class 0..6 of
    ``IKEA_OBJECT_CLASSES``, checked against ``categories`` when the file
    has them.  Each instance is the center of mass of its polygons
    (:func:`polygon_center`); an instance without a usable polygon is left
    out and counted in ``stats['instances without a polygon']``.
    """
    data = read_json(path, 'object masks (COCO layout)')
    if not isinstance(data, dict) or not isinstance(data.get('images'), list) or \
            not isinstance(data.get('annotations'), list):
        raise ReleaseError(f'malformed object file: {path}: needs "images" and "annotations" '
                           'lists (COCO layout)')
    for cat in data.get('categories') or []:
        cid, name = (cat.get('id'), cat.get('name')) if isinstance(cat, dict) else (None, None)
        if not isinstance(cid, int) or not 1 <= cid <= len(IKEA_OBJECT_CLASSES) or \
                name != IKEA_OBJECT_CLASSES[cid - 1]:
            raise ReleaseError(f'malformed object file: {path}: category {cid!r} = {name!r} '
                               f'does not match the IKEA ASM classes {IKEA_OBJECT_CLASSES}')
    frames = {}
    for image in data['images']:
        if not isinstance(image, dict) or 'id' not in image or 'file_name' not in image:
            raise ReleaseError(f'malformed object file: {path}: an image without "id" and '
                               '"file_name"')
        frame = frame_of_file_name(image['file_name'])
        if frame is None:
            raise ReleaseError(f'malformed object file: {path}: file_name '
                               f'{image["file_name"]!r} does not end in a frame number')
        frames[image['id']] = frame
    per_frame = {}
    for k, ann in enumerate(data['annotations']):
        if not isinstance(ann, dict) or ann.get('image_id') not in frames:
            raise ReleaseError(f'malformed object file: {path}: annotation {k} has no known '
                               '"image_id"')
        cid = ann.get('category_id')
        if isinstance(cid, bool) or not isinstance(cid, int) or \
                not 1 <= cid <= len(IKEA_OBJECT_CLASSES):
            raise ReleaseError(f'malformed object file: {path}: annotation {k}: category_id '
                               f'{cid!r} is not in 1..{len(IKEA_OBJECT_CLASSES)}')
        score = ann.get('score', 1.0)
        if isinstance(score, bool) or not isinstance(score, (int, float)) or \
                not 0.0 <= score <= 1.0:
            raise ReleaseError(f'malformed object file: {path}: annotation {k}: score '
                               f'{score!r} is not in [0, 1]')
        seg = ann.get('segmentation')
        if isinstance(seg, dict):
            raise ReleaseError(f'{path}: annotation {k}: RLE segmentation is not supported '
                               '(polygons only)')
        if not isinstance(seg, list) or not all(isinstance(p, list) for p in seg):
            raise ReleaseError(f'malformed object file: {path}: annotation {k}: segmentation '
                               'must be a list of polygons')
        try:
            center = polygon_center(seg, img_shape)
        except (TypeError, ValueError):
            raise ReleaseError(f'malformed object file: {path}: annotation {k}: polygon '
                               'holds non-numbers') from None
        if center is None:
            if stats is not None:
                stats['instances without a polygon'] += 1
            continue
        per_frame.setdefault(frames[ann['image_id']], []).append(
            (center[0], center[1], float(score), cid - 1))
    out = {}
    for frame, items in per_frame.items():
        arr = np.asarray(items, np.float64)
        order = np.argsort(-arr[:, 2], kind='stable')
        arr = arr[order]
        out[frame] = (arr[:, :2].astype(np.float32), arr[:, 2].astype(np.float32),
                      arr[:, 3].astype(np.int64))
    return out
