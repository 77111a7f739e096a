"""
Labelled segments of recordings: the ``bag,start_sec,end_sec,label`` file, and label topics.

The one reader of the segments format, for ``make-dataset`` (training sets)
and for scoring a recording against hand-made labels. A row is one labelled
span of one bag: seconds from the bag's first ``skeletons`` stamp, end
exclusive, any label text; unlabelled time is no class. Every problem is a
:class:`DatasetError` naming ``file:row`` and the value, so the tools can
stop before they read a bag or write a file. No torch, no ROS.
"""

import csv
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

HEADER = ('bag', 'start_sec', 'end_sec', 'label')


class DatasetError(ValueError):
    """The bags or labels cannot make a data set; ``str(e)`` is one line for users."""


@dataclass(frozen=True)
class Segment:
    """One labelled span of a bag: seconds from its first skeleton stamp, end exclusive."""

    bag: str
    start: float
    end: float
    label: str
    where: str  # 'file:row' (or the topic) for messages


def bag_name(path):
    """Return the name a CSV row uses for a bag: its basename without ``.mcap`` / ``.db3``."""
    name = Path(str(path).rstrip('/')).name
    for suffix in ('.mcap', '.db3'):
        if name.endswith(suffix):
            return name[:-len(suffix)]
    return name


def bag_names(paths):
    """Return ``{name: path}`` of the bags given; two bags of one name are an error."""
    out = {}
    for p in paths:
        name = bag_name(p)
        if name in out:
            raise DatasetError(f'bags {out[name]} and {p} have the same name {name!r}: a '
                               'segments file could not tell them apart; rename one')
        out[name] = p
    return out


def match_bag(value, names):
    """Return the bag name ``value`` (as given, basename or name) refers to, or None."""
    value = value.strip()
    for candidate in (value, bag_name(value)):
        if candidate in names:
            return candidate
    for name, path in names.items():
        if value == str(path) or value == str(path).rstrip('/'):
            return name
    return None


def _number(text, what, where):
    try:
        value = float(text)
    except ValueError:
        raise DatasetError(f'{where}: {what} {text.strip()!r} is not a number') from None
    if not math.isfinite(value):
        raise DatasetError(f'{where}: {what} {text.strip()!r} is not finite')
    return value


def read_segments_csv(path, names):
    """
    Return the Segments of a ``bag,start_sec,end_sec,label`` file, checked row by row.

    ``names`` is :func:`bag_names`' map; blank lines and lines starting with
    ``#`` are skipped. Every problem is a DatasetError naming ``file:row``.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8-sig')
    except FileNotFoundError:
        raise DatasetError(f'{path}: no such segments file') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f'{path}: cannot read it ({exc})') from None
    rows = list(csv.reader(text.splitlines()))
    lines = [(i + 1, row) for i, row in enumerate(rows)
             if row and any(c.strip() for c in row) and not row[0].lstrip().startswith('#')]
    if not lines:
        raise DatasetError(f'{path}: empty; expected the header {",".join(HEADER)}')
    number, header = lines[0]
    if tuple(c.strip() for c in header) != HEADER:
        raise DatasetError(f'{path}:{number}: header {",".join(header)!r}, expected '
                           f'{",".join(HEADER)!r}')
    out = []
    for number, row in lines[1:]:
        where = f'{path}:{number}'
        if len(row) != len(HEADER):
            raise DatasetError(f'{where}: {len(row)} fields in {",".join(row)!r}, expected 4 '
                               f'({",".join(HEADER)}; quote a label holding a comma)')
        bag, start, end, label = row
        name = match_bag(bag, names)
        if name is None:
            raise DatasetError(f'{where}: bag {bag.strip()!r} is not one of the bags given '
                               f'({", ".join(sorted(names))})')
        start = _number(start, 'start_sec', where)
        end = _number(end, 'end_sec', where)
        if start < 0:
            raise DatasetError(f'{where}: start_sec {start:g} is before the bag starts (0)')
        if not end > start:
            raise DatasetError(f'{where}: end_sec {end:g} is not after start_sec {start:g}')
        label = label.strip()
        if not label:
            raise DatasetError(f'{where}: empty label')
        out.append(Segment(name, start, end, label, where))
    if not out:
        raise DatasetError(f'{path}: no segments after the header')
    return out


def read_classes(path):
    """Return the class names of a ``--classes`` file (one a line, in order)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding='utf-8-sig').splitlines()
    except OSError as exc:
        raise DatasetError(f'{path}: cannot read the classes file ({exc.strerror or exc})') \
            from None
    names, seen = [], {}
    for number, line in enumerate(lines, 1):
        name = line.strip()
        if not name or name.startswith('#'):
            continue
        if name in seen:
            raise DatasetError(f'{path}:{number}: class {name!r} listed twice (first at row '
                               f'{seen[name]})')
        seen[name] = number
        names.append(name)
    if not names:
        raise DatasetError(f'{path}: no class names')
    return tuple(names)


def segments_from_truth(name, truth, t0, end, topic):
    """Return the Segments of a label topic: each run of one label, to the next change."""
    out = []
    truth = sorted(truth, key=lambda x: x[0])
    runs = [(t - t0, label) for i, (t, label) in enumerate(truth)
            if label and (i == 0 or truth[i - 1][1] != label)]
    for i, (start, label) in enumerate(runs):
        stop = runs[i + 1][0] if i + 1 < len(runs) else end
        start = max(start, 0.0)
        if stop > start:
            out.append(Segment(name, start, stop, label, f'{name}:{topic}'))
    return out


def label_in_force(segments, times):
    """Return the label of the segment covering each time (the latest-starting one), or None."""
    times = np.asarray(times, np.float64)
    which = np.full(times.shape, -1, np.int64)
    ordered = sorted(segments, key=lambda s: s.start)
    for k, seg in enumerate(ordered):
        which[(times >= seg.start) & (times < seg.end)] = k
    return [None if k < 0 else ordered[k].label for k in which.tolist()]


#: Two class names at most this many edits apart are taken for a typo of one another.
SIMILAR_EDITS = 2


def edit_distance(a, b):
    """Return the Levenshtein distance of two strings (insertions, deletions, substitutions)."""
    if len(a) < len(b):
        a, b = b, a
    row = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        prev, row[0] = row[0], i
        for j, cb in enumerate(b, 1):
            prev, row[j] = row[j], min(row[j] + 1, row[j - 1] + 1, prev + (ca != cb))
    return row[-1]


def similar_class(name, others):
    """
    Return ``(other, how)`` for the first of ``others`` ``name`` looks like a typo of, or None.

    Similar: equal but for case and spacing, or at most :data:`SIMILAR_EDITS`
    edits apart (``fetch prat`` and ``fetch part``); ``how`` says which, of
    ``name`` against ``other`` ("differs only in case or spacing from").
    """
    def folded(text):
        return ''.join(text.lower().split())
    for other in others:
        if other == name:
            continue
        if folded(other) == folded(name):
            return other, 'differs only in case or spacing from'
        edits = edit_distance(name, other)
        if edits <= SIMILAR_EDITS:
            return other, f'is {edits} edit{"s" if edits > 1 else ""} away from'
    return None


def read_label_map(path, allow_similar=False):
    """
    Return ``{label: class}`` of a ``label,class`` file (an empty class drops the label).

    For merging fine labels into coarse classes (or renaming them) without
    editing the segments: every label the segments use must be listed, so a
    typo is an error rather than a silent extra class; so is a class that
    looks like a typo of another (:func:`similar_class`) unless
    ``allow_similar`` (``--allow-similar-classes``).
    """
    path = Path(path)
    try:
        rows = list(csv.reader(path.read_text(encoding='utf-8-sig').splitlines()))
    except OSError as exc:
        raise DatasetError(f'{path}: cannot read the label map ({exc.strerror or exc})') \
            from None
    lines = [(i + 1, r) for i, r in enumerate(rows)
             if r and any(c.strip() for c in r) and not r[0].lstrip().startswith('#')]
    if not lines or tuple(c.strip() for c in lines[0][1]) != ('label', 'class'):
        where = f'{path}:{lines[0][0]}' if lines else str(path)
        raise DatasetError(f'{where}: expected the header label,class')
    out, first_row = {}, {}  # class -> the row it first appears in
    for number, row in lines[1:]:
        if len(row) != 2:
            raise DatasetError(f'{path}:{number}: {len(row)} fields in {",".join(row)!r}, '
                               'expected 2 (label,class)')
        label, target = row[0].strip(), row[1].strip()
        if label in out:
            raise DatasetError(f'{path}:{number}: label {label!r} mapped twice')
        out[label] = target
        if target and target not in first_row:
            near = None if allow_similar else similar_class(target, first_row)
            if near:
                other, how = near
                raise DatasetError(f'{path}:{number}: class {target!r} {how} class {other!r} '
                                   f'(row {first_row[other]}): a typo would become a class of '
                                   'its own; correct it, or keep both with '
                                   '--allow-similar-classes')
            first_row[target] = number
    return out


def apply_label_map(segments, mapping, path):
    """Return ``(segments relabelled, number dropped)``; a label not in the map is an error."""
    out, dropped = [], 0
    for seg in segments:
        if seg.label not in mapping:
            raise DatasetError(f'{seg.where}: label {seg.label!r} is not in the label map '
                               f'{path}')
        target = mapping[seg.label]
        if not target:
            dropped += 1
            continue
        out.append(Segment(seg.bag, seg.start, seg.end, target, seg.where))
    return out, dropped


def write_segments_csv(path, segments):
    """Write Segments as a ``bag,start_sec,end_sec,label`` file (to edit, or to score with)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'w', newline='') as f:
        writer = csv.writer(f, lineterminator='\n')
        writer.writerow(HEADER)
        for seg in segments:
            writer.writerow([seg.bag, f'{seg.start:.3f}', f'{seg.end:.3f}', seg.label])
