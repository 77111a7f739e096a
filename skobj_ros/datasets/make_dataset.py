"""
``make-dataset``: recorded bags of your own cell plus their labels -> a training set.

``python -m skobj_ros make-dataset BAG [BAG...] --segments SEGMENTS.csv --out
OUT.pkl`` writes the PYSKL annotation pickle ``train`` / ``evaluate`` read
(the layout ``synth`` and ``import-ikea-asm`` write, see
:mod:`skobj_ros.datasets.annotations`). The bags' ``skeletons`` / ``objects``
clouds go through the node's own parsing and validation
(:mod:`skobj_ros.messages.clouds`, :mod:`skobj_ros.bags.bagio`), skeleton frames are
paired with objects by the node's :class:`~skobj_ros.core.sync.Synchronizer`
and turned into clips by the node's :func:`~skobj_ros.core.window.frames_to_clip`
(with the chosen ``person_selection``), so a clip holds what the node would
have encoded from the same messages.

Labels
------
``SEGMENTS.csv`` has the header ``bag,start_sec,end_sec,label``: ``bag`` is a
bag as given on the command line (its basename, with or without ``.mcap``,
is enough), times are seconds from the bag's first ``skeletons`` stamp,
``end_sec`` exclusive, one row per labelled segment, any label text.
Unlabelled time is no class. ``--segments-from-topic TOPIC`` reads the
segments from a ``std_msgs/String`` topic of each bag instead (the label in
force from each message's log time to the next change, as ``infer-bag``
scores windows).

Clips
-----
One clip per segment (trimmed, as IKEA ASM's), and with ``--online-windows
WINDOW_SEC:STRIDE_SEC`` also the windows online recognition sees: cut every
STRIDE_SEC of bag time the way the node cuts them
(:func:`~skobj_ros.core.window.window_start`), labelled by the segment in
force at the window's last frame. The split is by bag (``--split
test=BAG,...`` or ``--test-fraction F``), never one recording on both
sides; ``--cameras`` keeps every listed view's clips of a multi-camera bag.
Classes are the sorted labels unless ``--classes FILE`` fixes their order.
A segment past the bag's end is clipped to it, one with fewer than
``--min-frames`` skeleton frames (or without a person) is dropped; both
are counted in the report, never silent.

Bad input -- a row naming an unknown bag, an end before its start, a
segment outside its bag, a bag without ``skeletons``, a malformed line --
is one line naming the file, the row and the value, exit 2, and nothing is
written at ``--out`` (the pickle is renamed into place only at the end).
No torch and no ROS are imported: the checks are cheap.
"""

from collections import Counter
from dataclasses import dataclass, field
import hashlib
from pathlib import Path
import sys

import numpy as np

from skobj_ros.core.persons import DEFAULT_SELECTION, PERSON_SELECTIONS
from skobj_ros.datasets.segments import (apply_label_map, bag_names, DatasetError, label_in_force,
                                         match_bag, read_classes, read_label_map,
                                         read_segments_csv, segments_from_truth)

VERSION = '1.0'


@dataclass
class Options:
    """How clips are cut (the command line's settings, with the node's defaults)."""

    windows: tuple = None          # (window_sec, stride_sec) or None
    min_frames: int = 8
    person_selection: str = DEFAULT_SELECTION
    keypoint_score_threshold: float = None  # None: the node's default
    max_persons: int = 8
    sync_slop: float = 0.05
    image_width: int = 1920
    image_height: int = 1080
    cameras: tuple = ()
    skeletons: str = None
    objects: str = None


@dataclass
class View:
    """The parsed frames of one camera of one bag, time-ordered."""

    bag: str
    camera: str
    frames: list                   # Frame (skeletons + paired objects), stamp order
    stamps: np.ndarray = None
    t0: float = 0.0
    end: float = 0.0               # seconds after t0 at which the recording ends
    stats: Counter = field(default_factory=Counter)


def parse_windows(text):
    """Return ``(window_sec, stride_sec)`` of ``--online-windows WINDOW_SEC:STRIDE_SEC``."""
    parts = str(text).split(':')
    try:
        window, stride = (float(p) for p in parts)
    except ValueError:
        raise DatasetError(f'--online-windows {text!r}: expected WINDOW_SEC:STRIDE_SEC, '
                           'e.g. 2:0.5') from None
    if not (0 < window <= 60 and 0 < stride <= 60):
        raise DatasetError(f'--online-windows {text!r}: both must be in (0, 60] seconds')
    return window, stride


# --------------------------------------------------------------------------- bags

def _topics_of(bag, options):
    """Return ``[(camera, skeleton topic, object topic or None)]`` of a bag, checked."""
    if not options.cameras:
        roles = bag.pick_roles(options.skeletons, options.objects)
        return [('', roles.skeletons, roles.objects)]
    out = []
    for cam in options.cameras:
        ns = cam.strip('/')
        found = {}
        for role in ('skeletons', 'objects'):
            hits = [t for t in bag.topics if t.rstrip('/').lstrip('/') == f'{ns}/{role}']
            if hits:
                bag.check_role(role, hits[0])
                found[role] = hits[0]
        if 'skeletons' not in found:
            raise DatasetError(f'{bag.path}: camera {cam!r} has no topic {ns}/skeletons '
                               f'(topics: {", ".join(bag.topics) or "none"})')
        out.append((ns, found['skeletons'], found.get('objects')))
    return out


def read_views(path, name, options, truth_topic=None):
    """
    Return ``(views, truth)`` of one bag: one :class:`View` per camera, parsed as the node does.

    ``truth`` is ``[(log time s, label)]`` of ``truth_topic`` (None when not
    asked). Messages that break the topic contract are dropped and counted
    by reason, as the node rejects them. A recording cut off by its writer's
    death is read to its last complete chunk, and said so on stderr.
    """
    from skobj_ros.bags.bagio import open_bag
    from skobj_ros.messages.clouds import objects_from_cloud, skeletons_from_cloud
    from skobj_ros.messages.errors import CloudError
    from skobj_ros.core.sync import Synchronizer
    from skobj_ros.layout import IKEA_OBJECT_CLASSES, NUM_JOINTS
    size = (options.image_width, options.image_height)
    with open_bag(path) as bag:
        if bag.recovered:
            print(f'make-dataset: {bag.recovered}', file=sys.stderr)
        cams = _topics_of(bag, options)
        topics = [t for _, sk, ob in cams for t in (sk, ob) if t]
        if truth_topic:
            if truth_topic not in bag.topics:
                raise DatasetError(f'{path}: --segments-from-topic {truth_topic}: no such topic '
                                   f'(topics: {", ".join(bag.topics)})')
            bag.check_role('ground_truth', truth_topic)
            topics.append(truth_topic)
        role_of = {}
        for cam, sk, ob in cams:
            role_of[sk] = (cam, 'skeletons')
            if ob:
                role_of[ob] = (cam, 'objects')
        skeletons = {cam: [] for cam, _, _ in cams}
        syncs = {cam: Synchronizer(options.sync_slop, buffer_sec=1e9, max_messages=10 ** 9)
                 for cam, _, _ in cams}
        stats = {cam: Counter() for cam, _, _ in cams}
        truth = []
        for message, msg in bag.decoded(topics):
            if message.topic == truth_topic:
                truth.append((message.log_ns * 1e-9, str(msg.data).strip()))
                continue
            cam, role = role_of[message.topic]
            try:
                if role == 'skeletons':
                    skeletons[cam].append(skeletons_from_cloud(msg, num_joints=NUM_JOINTS,
                                                               image_size=size))
                else:
                    syncs[cam].add_objects(objects_from_cloud(
                        msg, num_classes=len(IKEA_OBJECT_CLASSES), image_size=size))
            except CloudError as exc:
                stats[cam][f'rejected {role} messages ({exc.reason})'] += 1
    firsts = [min(s.stamp for s in frames) for frames in skeletons.values() if frames]
    if not firsts:
        raise DatasetError(f'{path}: no valid skeleton message on '
                           f'{", ".join(sk for _, sk, _ in cams)}')
    t0 = min(firsts)
    views = []
    for cam, frames in skeletons.items():
        frames.sort(key=lambda s: s.stamp)
        unique = {}
        for s in frames:  # a repeated stamp replaces the older frame, as in the window
            unique[s.stamp] = s
        if len(unique) < len(frames):
            stats[cam]['skeleton frames with a repeated stamp (newest kept)'] += \
                len(frames) - len(unique)
        frames = list(unique.values())
        paired = syncs[cam].pair(frames)
        stamps = np.fromiter((f.stamp for f in paired), np.float64, len(paired))
        period = float(np.median(np.diff(stamps))) if len(stamps) > 1 else 0.0
        end = (stamps[-1] - t0 + period) if len(stamps) else 0.0
        views.append(View(name, cam, paired, stamps, t0, end, stats[cam]))
    return views, truth


# --------------------------------------------------------------------------- clips

def _floor(options):
    from skobj_ros.core.params import default
    value = options.keypoint_score_threshold
    return default('keypoint_score_threshold') if value is None else float(value)


def _clip(view, lo, hi, label, options, frame_dir, extra, worker=None):
    """
    Return the clip of frames ``[lo, hi)`` of ``view``, or None without a person.

    ``worker`` (a dict, ``track`` and ``since``) carries the worker rule's
    track from one window of the view to the next, as the node does.
    """
    from skobj_ros.core.params import default
    from skobj_ros.core.window import frames_to_clip
    from skobj_ros.layout import NUM_JOINTS
    frames = view.frames[lo:hi]
    worker = {} if worker is None else worker
    since = worker.get('since')
    clip = frames_to_clip(frames, num_joints=NUM_JOINTS,
                          img_shape=(options.image_height, options.image_width),
                          max_persons=options.max_persons,
                          person_selection=options.person_selection,
                          score_floor=_floor(options),
                          object_threshold=default('object_score_threshold'),
                          prefer=worker.get('track'),
                          held_sec=0.0 if since is None or not frames else
                          frames[-1].stamp - since)
    track = clip.pop('person_track', None)
    clip.pop('person_tracks', None)
    if track is not None and track != worker.get('track') and frames:
        worker.update(track=track, since=frames[-1].stamp)
    if clip['keypoint'].shape[0] == 0 or not (clip['keypoint_score'] > 0).any():
        return None
    clip.update({'label': label, 'frame_dir': frame_dir, 'bag': view.bag,
                 'view': view.camera or 'camera', 'original_shape': clip['img_shape'], **extra})
    return clip


def segment_clips(view, segments, index, options, stats):
    """Return the trimmed clips of ``segments`` in ``view`` (one per segment kept)."""
    out = []
    rel = view.stamps - view.t0
    for k, seg in enumerate(segments):
        if seg.start >= view.end:
            raise DatasetError(f'{seg.where}: segment [{seg.start:g}, {seg.end:g}) of bag '
                               f'{seg.bag!r} is outside the bag (it ends at {view.end:.3f} s)')
        end = seg.end
        if end > view.end + 1e-6:
            stats['segments clipped at the end of their bag'] += 1
            end = view.end
        lo = int(np.searchsorted(rel, seg.start - 1e-9, side='left'))
        hi = int(np.searchsorted(rel, end - 1e-9, side='left'))
        if hi - lo < options.min_frames:
            stats[f'dropped segments: fewer than --min-frames {options.min_frames} frames'] += 1
            continue
        tag = f'{view.bag}/{view.camera or "camera"}/seg{k:04d}_{seg.start:.2f}-{end:.2f}'
        clip = _clip(view, lo, hi, index[seg.label], options, tag,
                     {'segment': [float(seg.start), float(end)], 'action': seg.label})
        if clip is None:
            stats['dropped segments: no person seen'] += 1
            continue
        out.append(clip)
    return out


def window_clips(view, segments, index, options, stats):
    """Return the stride windows of ``view`` labelled by the segment in force at their end."""
    from skobj_ros.core.window import window_start
    window, stride = options.windows
    stamps = view.stamps
    if not len(stamps):
        return []
    ticks = view.t0 + stride * np.arange(1, int((stamps[-1] - view.t0) / stride) + 2)
    ends = np.searchsorted(stamps, ticks + 1e-9, side='right')  # frames up to each tick
    ends = np.unique(ends[ends > 0])  # a tick without a fresh frame cuts nothing (the node)
    times = stamps[ends - 1] - view.t0
    labels = label_in_force(segments, times.tolist())
    stamp_list = stamps.tolist()
    out, worker = [], {}
    for k, (hi, label) in enumerate(zip(ends.tolist(), labels)):
        if label is None:
            stats['windows ending in unlabelled time (not clips)'] += 1
            continue
        lo = window_start(stamp_list, stamp_list[hi - 1], window)
        if hi - lo < options.min_frames:
            stats[f'dropped windows: fewer than --min-frames {options.min_frames} frames'] += 1
            continue
        t_end = stamp_list[hi - 1] - view.t0
        tag = f'{view.bag}/{view.camera or "camera"}/win{k:05d}_{t_end:.2f}'
        clip = _clip(view, lo, hi, index[label], options, tag,
                     {'window_end': float(t_end), 'action': label}, worker)
        if clip is None:
            stats['dropped windows: no person seen'] += 1
            continue
        out.append(clip)
    return out


# --------------------------------------------------------------------------- the data set

def choose_test_bags(names, split=None, test_fraction=None, seed=0):
    """Return the test bags: those ``split`` names, or a seeded ``test_fraction`` of them."""
    if split is not None and test_fraction is not None:
        raise DatasetError('give --split or --test-fraction, not both')
    if split is not None:
        key, sep, value = split.partition('=')
        if key.strip() != 'test' or not sep or not value.strip():
            raise DatasetError(f'--split {split!r}: expected test=BAG[,BAG...]')
        chosen = []
        for item in value.split(','):
            name = match_bag(item, names)
            if name is None:
                raise DatasetError(f'--split: bag {item.strip()!r} is not one of the bags given '
                                   f'({", ".join(sorted(names))})')
            chosen.append(name)
        if len(set(chosen)) == len(names):
            raise DatasetError('--split: every bag is a test bag; nothing is left to train on')
        return sorted(set(chosen))
    if test_fraction is None:
        return []
    if not 0 < test_fraction < 1:
        raise DatasetError(f'--test-fraction {test_fraction:g}: must be in (0, 1)')
    if len(names) < 2:
        raise DatasetError('--test-fraction needs at least two bags (the split is by bag, '
                           'never one recording on both sides)')
    count = min(len(names) - 1, max(1, int(round(test_fraction * len(names)))))
    order = np.random.default_rng(seed).permutation(sorted(names))
    return sorted(str(n) for n in order[:count])


def _sha256(path):
    path = Path(path)
    files = sorted(p for p in path.rglob('*') if p.is_file()) if path.is_dir() else [path]
    digest = hashlib.sha256()
    for f in files:
        with open(f, 'rb') as handle:
            for block in iter(lambda: handle.read(1 << 20), b''):
                digest.update(block)
    return digest.hexdigest()


@dataclass
class Labels:
    """Where the segments come from and how their labels become classes."""

    csv: str = None            # a bag,start_sec,end_sec,label file
    topic: str = None          # or a std_msgs/String topic of each bag
    classes: str = None        # a file fixing the class order
    label_map: str = None      # a label,class file merging or renaming labels
    allow_similar: bool = False  # keep label-map classes that look like typos of one another

    def check(self):
        """Raise DatasetError unless exactly one source is given."""
        if (self.csv is None) == (self.topic is None):
            raise DatasetError('give the labels: --segments SEGMENTS.csv or '
                               '--segments-from-topic TOPIC (one of them)')


def _check_classes(segments, fixed, path):
    for seg in segments:
        if seg.label not in fixed:
            raise DatasetError(f'{seg.where}: label {seg.label!r} is not in --classes {path}')


def read_labels(names, views_of, truths, labels, stats):
    """Return ``{bag: [Segment]}`` after the label map, checked against the classes."""
    if labels.csv:
        segments = read_segments_csv(labels.csv, names)
    else:
        segments = []
        for name, views in views_of.items():
            found = segments_from_truth(name, truths[name], views[0].t0,
                                        max(v.end for v in views), labels.topic)
            if not found:
                raise DatasetError(f'{names[name]}: {labels.topic} holds no label')
            segments += found
    if labels.label_map:
        segments, dropped = apply_label_map(
            segments, read_label_map(labels.label_map, labels.allow_similar), labels.label_map)
        if dropped:
            stats['segments dropped by the label map (empty class)'] += dropped
    if labels.classes:
        _check_classes(segments, read_classes(labels.classes), labels.classes)
    return {name: [s for s in segments if s.bag == name] for name in names}


def build_dataset(bags, options, labels, split=None, test_fraction=None, seed=0):
    """
    Read the bags and labels; return ``(annotation dict, stats Counter, segments by bag)``.

    Nothing is written here. Raises DatasetError (or BagError) with one line
    on bad input; the label files and the split are checked before any bag
    is read.
    """
    from skobj_ros.layout import IKEA_OBJECT_CLASSES
    labels.check()
    if options.person_selection not in PERSON_SELECTIONS:
        raise DatasetError(f'--persons {options.person_selection!r}: must be one of '
                           f'{PERSON_SELECTIONS}')
    from skobj_ros.core.params import check_value
    why = check_value('keypoint_score_threshold', _floor(options))
    if why:
        raise DatasetError(f'--keypoint-score-threshold: {why}')
    if options.min_frames < 1:
        raise DatasetError(f'--min-frames {options.min_frames}: must be at least 1')
    names = bag_names(bags)
    # The cheap checks first: label files and the split, before any bag is read.
    if labels.csv:
        read_labels(names, {}, {}, labels, Counter())
    elif labels.label_map:
        read_label_map(labels.label_map, labels.allow_similar)
    fixed = read_classes(labels.classes) if labels.classes else None
    test_bags = set(choose_test_bags(names, split, test_fraction, seed))
    stats = Counter()
    views_of, truths = {}, {}
    for name, path in names.items():
        views_of[name], truths[name] = read_views(path, name, options, labels.topic)
        for view in views_of[name]:
            stats.update(view.stats)
    by_bag = read_labels(names, views_of, truths, labels, stats)
    for name, segs in by_bag.items():
        if not segs:
            stats['bags without any segment (no clips)'] += 1
    found = sorted({s.label for segs in by_bag.values() for s in segs})
    class_names = fixed or tuple(found)
    index = {c: i for i, c in enumerate(class_names)}
    annotations = []
    split_lists = {'train': [], 'test': [], 'train_segments': [], 'test_segments': [],
                   'train_windows': [], 'test_windows': []}
    for name, views in views_of.items():
        side = 'test' if name in test_bags else 'train'
        for view in views:
            clips = segment_clips(view, by_bag[name], index, options, stats)
            kinds = [('segments', clips)]
            if options.windows:
                kinds.append(('windows', window_clips(view, by_bag[name], index, options,
                                                      stats)))
            for kind, items in kinds:
                for clip in items:
                    annotations.append(clip)
                    split_lists[side].append(clip['frame_dir'])
                    split_lists[f'{side}_{kind}'].append(clip['frame_dir'])
    if not split_lists['train']:
        raise DatasetError('no training clips: every segment of the training bags was dropped '
                           '(see --min-frames) or all bags are test bags')
    if not options.windows:
        split_lists = {k: v for k, v in split_lists.items() if not k.endswith('_windows')}
    counts = Counter((a['label'], side) for side in ('train', 'test')
                     for a in annotations if a['frame_dir'] in set(split_lists[side]))
    for c, n in index.items():
        if not counts[(n, 'train')]:
            stats[f'note: class {c!r} has no training clip'] += 1
    data = {
        'split': split_lists, 'annotations': annotations, 'classes': class_names,
        'object_classes': IKEA_OBJECT_CLASSES,
        'person_selection': options.person_selection,
        'generator': {
            'name': 'skobj_ros.make_dataset', 'version': VERSION, 'seed': int(seed),
            'parameters': {
                'bags': {name: {'path': str(path), 'sha256': _sha256(path),
                                'split': 'test' if name in test_bags else 'train'}
                         for name, path in names.items()},
                'segments': (None if labels.csv is None else
                             {'path': str(labels.csv), 'sha256': _sha256(labels.csv)}),
                'segments_from_topic': labels.topic,
                'classes_file': labels.classes, 'label_map': labels.label_map,
                'windows': None if not options.windows else list(options.windows),
                'min_frames': options.min_frames,
                'person_selection': options.person_selection,
                'keypoint_score_threshold': _floor(options),
                'max_persons': options.max_persons, 'sync_slop': options.sync_slop,
                'image_size': [options.image_width, options.image_height],
                'cameras': list(options.cameras),
            },
        },
    }
    stats['clips'] = len(annotations)
    return data, stats, by_bag


def format_report(data, stats):
    """Return the lines printed after a run: clips per split and class, then every drop."""
    index = {n: i for i, n in enumerate(data['classes'])}
    label_of = {a['frame_dir']: a['label'] for a in data['annotations']}
    lines = []
    for side in ('train', 'test'):
        per = Counter(label_of[d] for d in data['split'][side])
        kinds = [k for k in (f'{side}_segments', f'{side}_windows') if k in data['split']]
        detail = ', '.join(f'{k.split("_")[1]} {len(data["split"][k])}' for k in kinds)
        lines.append(f'  {side}: {len(data["split"][side])} clips ({detail}): '
                     + ', '.join(f'{c} {per[i]}' for c, i in index.items()))
    for key in sorted(k for k in stats if k != 'clips'):
        lines.append(f'  {key}: {stats[key]}')
    return '\n'.join(lines)
