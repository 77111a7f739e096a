"""
Import the IKEA ASM release: trimmed clips as an annotation pickle, or one scan as a bag.

``python -m skobj_ros import-ikea-asm ROOT --out OUT.pkl`` writes the PYSKL
layout that ``train``, ``evaluate`` and ``ablation`` read, with the object
fields of the synthetic set (see :mod:`skobj_ros.datasets.synth`): one clip
per action segment and camera view, holding the Keypoint R-CNN skeleton of
the worker (``--persons active``: the person the official loader keeps, the
paper's protocol) and the centers of mass of the furniture-part masks.
``--bag OUT.mcap --scan F/S --view V`` writes one whole
scan as a bag in the topic contract, with its per-frame labels on
``/ground_truth``, for ``infer-bag`` and ``replay``.

Annotation file
---------------
``{'split': {'train': [frame_dir, ...], 'test': [...]}, 'annotations': [clip,
...], 'classes': names, 'object_classes': IKEA_OBJECT_CLASSES, 'generator':
{...}}``.  Each clip: ``keypoint`` float32 ``[1, T, 17, 2]``,
``keypoint_score`` float32 ``[1, T, 17]`` (in [0, 1], see
:func:`~skobj_ros.datasets.ikea_asm_release.map_scores`), ``total_frames``,
``img_shape`` / ``original_shape`` ``(1080, 1920)``, ``label``, ``frame_dir``
(``<Furniture>/<scan>/<view>/<start>-<end>``), ``scan``, ``view``,
``segment`` (``[start, end]``, inclusive frame indices of the scan) and
``action`` (the release's label name); with objects also ``object_xy``
``[T, K, 2]``, ``object_score`` ``[T, K]`` and ``object_class`` ``[T, K]``
(sorted by decreasing score, padded with score 0 and class -1).  Without
objects (``--objects none``) the object fields are absent, so a model that
needs them is refused by ``train`` instead of learning from empty frames.

Every bad input is one line and exit code 2, and ``--out`` is written to a
temporary file renamed into place only when everything was read.
"""

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
import string
import sys

import numpy as np

from skobj_ros.datasets import ikea_asm_release as rel
from skobj_ros.datasets.verbs import NA, verb_classes, verb_of
from skobj_ros.layout import IKEA_OBJECT_CLASSES, NUM_JOINTS

VERSION = '1.0'
OBJECT_SOURCES = ('gt', 'none')
OBJECT_VIEWS = ('top', 'own', 'copy-top')
LABEL_SETS = ('actions', 'verbs')
BAG_PERSONS = ('selected', 'all')
#: Which person a clip holds: the worker (the package's rule) or the official loader's active
#: person (the paper's protocol).
PERSONS = ('worker', 'active')
_PATTERN_KEYS = frozenset(('root', 'furniture', 'scan', 'scan_path', 'view'))
# gt_segments.json's "subset" values (toolbox/export_action_gt_db_to_json.py) -> split names.
_SUBSETS = {'training': 'train', 'testing': 'test', 'train': 'train', 'test': 'test'}


@dataclass
class Options:
    """What to import and how (the command-line options, with the release's defaults)."""

    views: tuple = rel.VIEWS
    objects: str = 'gt'
    object_views: str = 'own'
    labels: str = 'actions'
    drop_na: bool = False
    pose_subdir: str = rel.POSE_SUBDIR
    pose_scores: str = rel.SCORE_MAPS[0]
    segments: str = None
    segment_end: str = rel.SEGMENT_ENDS[0]
    persons: str = PERSONS[0]
    train_file: str = rel.TRAIN_FILE
    test_file: str = rel.TEST_FILE
    fps: float = rel.FPS
    progress: bool = True

    def check(self):
        """Raise ValueError for option values that cannot work together."""
        views = tuple(dict.fromkeys(self.views))
        bad = [v for v in views if v not in rel.VIEWS]
        if not views or bad:
            raise ValueError(f'--views: {bad[0] if bad else "none"!r} is not one of '
                             f'{", ".join(rel.VIEWS)}')
        self.views = views
        if self.object_views not in OBJECT_VIEWS:
            raise ValueError(f'--object-views must be one of {OBJECT_VIEWS}')
        if self.object_views == 'top':
            if rel.TOP_VIEW not in views:
                raise ValueError(f'--object-views top keeps only the top view ({rel.TOP_VIEW}), '
                                 f'which --views leaves out')
            self.views = (rel.TOP_VIEW,)
        if self.labels not in LABEL_SETS:
            raise ValueError(f'--labels must be one of {LABEL_SETS}')
        if self.pose_scores not in rel.SCORE_MAPS:
            raise ValueError(f'--pose-scores must be one of {rel.SCORE_MAPS}')
        if self.segment_end not in rel.SEGMENT_ENDS:
            raise ValueError(f'--segment-end must be one of {rel.SEGMENT_ENDS}')
        if self.persons not in PERSONS:
            raise ValueError(f'--persons must be one of {PERSONS}')
        if not (self.fps > 0 and np.isfinite(self.fps)):
            raise ValueError(f'--fps must be > 0, got {self.fps}')
        if self.objects not in OBJECT_SOURCES:
            keys = {f for _, f, _, _ in string.Formatter().parse(self.objects) if f is not None}
            unknown = sorted(keys - _PATTERN_KEYS)
            if unknown or '' in keys:
                raise ValueError(f'--objects pattern {self.objects!r}: unknown placeholder '
                                 f'{{{unknown[0] if unknown else ""}}} (use '
                                 f'{", ".join("{" + k + "}" for k in sorted(_PATTERN_KEYS))})')
            if 'scan' not in keys and 'scan_path' not in keys:
                raise ValueError(f'--objects pattern {self.objects!r} names no {{scan}} or '
                                 '{scan_path}: every scan would read the same file')
        return self


@dataclass
class Release:
    """The release's index files and segments, read and checked once."""

    root: Path
    classes: tuple
    splits: dict
    segments: dict
    subsets: dict
    options: Options
    stats: Counter = field(default_factory=Counter)
    _objects: dict = field(default_factory=dict)

    def split_of(self, scan):
        """Return 'train', 'test' or None for a scan."""
        for name, scans in self.splits.items():
            if scan in scans:
                return name
        return None


def open_release(root, options):
    """Read the index files and segments of a release; raise ReleaseError on bad input."""
    root = rel.check_root(root)
    classes = rel.read_classes(root)
    splits = rel.read_splits(root, options.train_file, options.test_file)
    seg_path = Path(options.segments) if options.segments else root / rel.SEGMENTS_FILE
    segments, subsets = rel.read_segments(seg_path, classes, options.segment_end)
    release = Release(root, classes, splits, segments, subsets, options)
    for name, scans in splits.items():
        file = options.train_file if name == 'train' else options.test_file
        for scan in scans:
            if scan not in segments:
                raise rel.ReleaseError(f'scan {scan} (in {file}) has no entry in {seg_path}')
    return release


def label_space(classes, labels='actions', drop_na=False):
    """
    Return ``(output class names, old index -> new index or -1, why -1)`` for a label set.

    ``actions`` keeps the release's classes (without ``NA`` under
    ``drop_na``); ``verbs`` maps them by :func:`~skobj_ros.datasets.verbs.verb_of`.
    """
    if labels == 'verbs':
        names, mapping = verb_classes(classes, keep_na=not drop_na)
    else:
        names = tuple(c for c in classes if not (drop_na and c == NA))
        mapping = [names.index(c) if c in names else -1 for c in classes]
    why = {}
    for old, new in zip(classes, mapping):
        if new < 0:
            why[old] = ('NA clips (--drop-na)' if old == NA
                        else f'{old!r} clips: no verb (--labels verbs)')
    return tuple(names), mapping, why


# --------------------------------------------------------------------------- poses

def _pose_folder(release, scan, view):
    folder = rel.pose_dir(release.root, scan, view, release.options.pose_subdir)
    if not folder.is_dir():
        split = release.split_of(scan)
        file = release.options.train_file if split == 'train' else release.options.test_file
        listed = f' (listed in {file})' if split else ''
        raise rel.ReleaseError(f'scan {scan}{listed} has no poses for {view}: missing folder '
                               f'{folder}')
    frames = rel.list_pose_frames(folder)
    if frames.size == 0:
        raise rel.ReleaseError(f'scan {scan} has no poses for {view}: no '
                               f'scan_video_<frame>_keypoints.json files in {folder}')
    return folder, frames


def _check_segments(release, scan, view, frames):
    """Raise if a segment of ``scan`` reaches past the frames ``view`` has poses for."""
    n = int(frames[-1]) + 1
    for k, (start, end, _) in enumerate(release.segments[scan]):
        if end >= n:
            raise rel.ReleaseError(f'segment outside the frames: {scan} segment {k} [{start}, '
                                   f'{end}] ends after frame {n - 1}, the last with a pose in '
                                   f'{view}')
    return n


def read_people(folder, frames, have):
    """Return each frame's ``(keypoints, raw scores, boxes)``; a missing file is an error."""
    missing = np.setdiff1d(frames, have)
    if missing.size:
        raise rel.ReleaseError(f'missing file: {rel.pose_path(folder, missing[0])} (pose of a '
                               'frame inside a segment)')
    return [rel.read_pose_file(rel.pose_path(folder, f)) for f in frames]


def select_people(people, stats, score_map, center, persons='worker', objects=None):
    """
    Return keypoints ``[T, 1, 17, 2]`` and scores ``[T, 1, 17]`` of one person of a segment.

    ``persons`` ``worker`` (the default): the detections are linked into
    tracks (:func:`~skobj_ros.core.persons.link_tracks`; the release has no
    track ids) and the worker's is kept (:func:`~skobj_ros.core.persons.select_worker`,
    with ``objects``: the clip's padded object arrays, when the view has
    them); ``active``: each frame's active person, the official loader's
    rule (the paper's protocol). A frame without a detection gets score 0
    and coordinates 0 (a missing person, as everywhere in this package).
    """
    if persons not in PERSONS:
        raise ValueError(f'--persons must be one of {PERSONS}')
    if persons == 'worker':
        return _worker_of(people, stats, score_map, center, objects)
    t = len(people)
    kp = np.zeros((t, 1, NUM_JOINTS, 2), np.float32)
    score = np.zeros((t, 1, NUM_JOINTS), np.float32)
    for i, (xy, raw, boxes) in enumerate(people):
        if len(xy) == 0:
            stats['frames without a detected person'] += 1
            continue
        if len(xy) > 1:
            stats['frames with several people (active-person rule applied)'] += 1
        k = rel.active_person(xy, boxes, center)
        kp[i, 0] = xy[k]
        score[i, 0] = rel.map_scores(raw[k], score_map)
    return kp, score


def _worker_of(people, stats, score_map, center, objects=None):
    """Return the worker's joints of a segment's detections (see :func:`select_people`)."""
    from skobj_ros.core.persons import link_tracks, select_worker
    from skobj_ros.core.params import KEYPOINT_SCORE_THRESHOLD
    t = len(people)
    for xy, _, _ in people:
        if len(xy) == 0:
            stats['frames without a detected person'] += 1
        elif len(xy) > 1:
            stats['frames with several people (worker rule applied)'] += 1
    kp, score = all_people(people, score_map)
    kp, score = link_tracks(kp, score, KEYPOINT_SCORE_THRESHOLD)
    clip = {'keypoint': kp, 'keypoint_score': score, 'total_frames': t,
            'img_shape': (int(2 * center[1]), int(2 * center[0])), **(objects or {})}
    chosen = select_worker(clip, KEYPOINT_SCORE_THRESHOLD)
    out_kp = np.zeros((t, 1, NUM_JOINTS, 2), np.float32)
    out_score = np.zeros((t, 1, NUM_JOINTS), np.float32)
    if len(chosen['keypoint']):
        out_kp[:, 0], out_score[:, 0] = chosen['keypoint'][0], chosen['keypoint_score'][0]
    return out_kp, out_score


# --------------------------------------------------------------------------- objects

def object_file(release, scan, view):
    """
    Return the object file whose masks ``view`` of ``scan`` gets, or None for no objects.

    ``own``: the view's own masks (ground truth exists for the top view only;
    a ``--objects`` pattern without ``{view}`` describes top-view masks);
    ``copy-top``: the top view's masks for every view; ``top``: only the top
    view is imported.
    """
    opts = release.options
    if opts.objects == 'none':
        return None
    source = rel.TOP_VIEW if opts.object_views in ('copy-top', 'top') else view
    if opts.objects == 'gt':
        if source != rel.TOP_VIEW:
            return None
        return rel.object_gt_path(release.root, scan, release.split_of(scan))
    if '{view}' not in opts.objects and source != rel.TOP_VIEW:
        return None
    furniture, name = scan.split('/')
    return Path(opts.objects.format(root=release.root, furniture=furniture, scan=name,
                                    scan_path=scan, view=source))


def view_objects(release, scan, view):
    """
    Return ``{frame: (xy, score, class)}`` of a view, and whether a file provided it.

    ``(None, False)`` with ``--objects none`` (clips get no object fields);
    ``({}, False)`` for a view without masks (its clips get empty objects).
    """
    path = object_file(release, scan, view)
    if path is None:
        return (None if release.options.objects == 'none' else {}), False
    key = str(path)
    if key not in release._objects:
        if not path.is_file():
            raise rel.ReleaseError(f'missing file: {path} (object masks of {scan})')
        release._objects.clear()  # one scan at a time: views of a scan share the top view's file
        release._objects[key] = rel.read_coco_objects(path, rel.IMG_SHAPE, release.stats)
    return release._objects[key], True


def pad_objects(objects, frames, stats=None):
    """Return the padded ``object_xy``, ``object_score``, ``object_class`` of ``frames``."""
    t = len(frames)
    found = [objects.get(int(f)) for f in frames]
    k = max([len(x[1]) for x in found if x is not None] + [0])
    xy = np.zeros((t, k, 2), np.float32)
    score = np.zeros((t, k), np.float32)
    cls = np.full((t, k), -1, np.int64)
    for i, item in enumerate(found):
        if item is None or not len(item[1]):
            if stats is not None:
                stats['frames without objects'] += 1
            continue
        n = len(item[1])
        xy[i, :n], score[i, :n], cls[i, :n] = item
    return {'object_xy': xy, 'object_score': score, 'object_class': cls}


# --------------------------------------------------------------------------- clips

def _progress(total, enabled, desc):
    from tqdm import tqdm
    return tqdm(total=total, disable=not enabled, file=sys.stderr, desc=desc, unit='view',
                dynamic_ncols=True, leave=False)


def build_dataset(root, options):
    """
    Read the release and return ``(annotation dict, stats Counter)``.

    Raises ReleaseError (bad input) or ValueError (bad options); nothing is
    written here.
    """
    options.check()
    release = open_release(root, options)
    names, mapping, why = label_space(release.classes, options.labels, options.drop_na)
    stats = release.stats
    listed = set(release.splits['train']) | set(release.splits['test'])
    stats['skipped: scans in the segments file but in no split file'] += sum(
        1 for s in release.segments if s not in listed)
    center = (rel.IMG_SHAPE[1] / 2.0, rel.IMG_SHAPE[0] / 2.0)
    annotations, split = [], {'train': [], 'test': []}
    dirs = set()
    total = sum(len(v) for v in release.splits.values()) * len(options.views)
    with _progress(total, options.progress, 'import-ikea-asm') as bar:
        for split_name in ('train', 'test'):
            for scan in release.splits[split_name]:
                subset = _SUBSETS.get(release.subsets.get(scan), split_name)
                if subset != split_name:
                    stats['note: scans whose "subset" disagrees with the split files'] += 1
                segments = release.segments[scan]
                for view in options.views:
                    folder, have = _pose_folder(release, scan, view)
                    _check_segments(release, scan, view, have)
                    objects, sourced = view_objects(release, scan, view)
                    for start, end, action in segments:
                        label = mapping[release.classes.index(action)]
                        if label < 0:
                            stats[f'skipped: {why[action]}'] += 1
                            continue
                        frames = np.arange(start, end + 1)
                        people = read_people(folder, frames, have)
                        padded = None if objects is None else pad_objects(objects, frames)
                        kp, score = select_people(people, stats, options.pose_scores, center,
                                                  options.persons, padded)
                        frame_dir = f'{scan}/{view}/{start:06d}-{end:06d}'
                        base, n = frame_dir, 1
                        while frame_dir in dirs:
                            n += 1
                            frame_dir = f'{base}#{n}'
                        dirs.add(frame_dir)
                        clip = {
                            'keypoint': kp.transpose(1, 0, 2, 3).copy(),
                            'keypoint_score': score.transpose(1, 0, 2).copy(),
                            'total_frames': int(len(frames)),
                            'img_shape': rel.IMG_SHAPE, 'original_shape': rel.IMG_SHAPE,
                            'label': int(label), 'frame_dir': frame_dir, 'scan': scan,
                            'view': view, 'segment': [int(start), int(end)], 'action': action,
                        }
                        if objects is not None:
                            clip.update(pad_objects(objects, frames,
                                                    stats if sourced else None))
                        annotations.append(clip)
                        split[split_name].append(frame_dir)
                        stats['clips'] += 1
                    bar.update(1)
    if not annotations:
        raise rel.ReleaseError('no clips: every segment was skipped (see the options)')
    data = {
        'split': split, 'annotations': annotations, 'classes': names,
        'object_classes': IKEA_OBJECT_CLASSES,
        'person_selection': options.persons,  # worker, or the official loader's active one
        'generator': {
            'name': 'skobj_ros.ikea_asm', 'version': VERSION, 'seed': None,
            'parameters': {
                'root': str(release.root), 'views': list(options.views),
                'objects': options.objects, 'object_views': options.object_views,
                'labels': options.labels, 'drop_na': options.drop_na,
                'pose_subdir': options.pose_subdir, 'pose_scores': options.pose_scores,
                'segment_end': options.segment_end, 'fps': options.fps,
                'persons': options.persons,
                'release_classes': list(release.classes),
            },
        },
    }
    return data, stats


# --------------------------------------------------------------------------- bag

def scan_labels(release, scan, n):
    """Return the release class index of each of the ``n`` frames of a scan (0 = NA)."""
    index = np.zeros(n, np.int64)  # NA where no segment covers a frame
    for start, end, action in release.segments[scan]:
        index[start:end + 1] = release.classes.index(action)
    return index


def label_names(classes, labels='actions'):
    """Return the ground-truth name of each release class: itself, or its verb (``verbs``)."""
    if labels == 'verbs':
        return [verb_of(c) or c for c in classes]
    return list(classes)


def all_people(people, score_map):
    """Return every detection of each frame, padded: ``[M, T, 17, 2]``, ``[M, T, 17]``."""
    t = len(people)
    m = max([len(xy) for xy, _, _ in people] + [0])
    kp = np.zeros((m, t, NUM_JOINTS, 2), np.float32)
    score = np.zeros((m, t, NUM_JOINTS), np.float32)
    for i, (xy, raw, _) in enumerate(people):
        kp[:len(xy), i] = xy
        score[:len(xy), i] = rel.map_scores(raw, score_map)
    return kp, score


def export_bag(root, options, scan, view, out, persons='selected'):
    """
    Write one scan's view as a bag (skeletons, objects, ground truth); return the frame count.

    Every frame of the view is a message, stamped ``i / fps`` after a fixed
    start (the demo bag's writer, :func:`skobj_ros.bags.demo_bag.write_stream_bag`).
    ``persons``: ``selected`` publishes the person ``options.persons`` picks
    (what the imported clips hold), ``all`` every detection of the frame, as
    a live pose estimator would (ids are the detection rank; the release
    has no tracks).  With ``--objects none`` the bag has no object topic.
    """
    from skobj_ros.bags.demo_bag import write_stream_bag
    options.check()
    if view not in rel.VIEWS:
        raise ValueError(f'--view must be one of {rel.VIEWS}, got {view!r}')
    if persons not in BAG_PERSONS:
        raise ValueError(f'--bag-persons must be one of {BAG_PERSONS}')
    release = open_release(root, options)
    scan = scan.strip('/')
    if scan not in release.segments:
        raise rel.ReleaseError(f'--scan {scan}: not in the segments file (no ground truth)')
    folder, have = _pose_folder(release, scan, view)
    n = _check_segments(release, scan, view, have)
    frames = np.arange(n)
    people = read_people(folder, frames, have)
    objects, sourced = view_objects(release, scan, view)
    center = (rel.IMG_SHAPE[1] / 2.0, rel.IMG_SHAPE[0] / 2.0)
    if persons == 'selected':
        padded = None if objects is None else pad_objects(objects, frames)
        kp, score = select_people(people, release.stats, options.pose_scores, center,
                                  options.persons, padded)
        kp, score = kp.transpose(1, 0, 2, 3), score.transpose(1, 0, 2)
    else:
        kp, score = all_people(people, options.pose_scores)
    stream = {'keypoint': kp, 'keypoint_score': score, 'label': scan_labels(release, scan, n),
              'classes': label_names(release.classes, options.labels)}
    stream.update(pad_objects(objects or {}, frames, release.stats if sourced else None))
    count = write_stream_bag(out, stream, n, options.fps, objects=objects is not None)
    return count, release.stats
