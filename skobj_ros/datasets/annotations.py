"""
The annotation pickle: PYSKL's layout (``split`` + ``annotations``), read and written once.

Synthetic data (:mod:`skobj_ros.datasets.synth`), converted data sets,
training and evaluation all go through these functions.  Pickles can run
code when loaded: read only files you made or trust.
"""

import os
from pathlib import Path
import pickle

#: Per-frame object fields of the annotation layout (see skobj_ros.datasets.synth).
OBJECT_FIELDS = ('object_xy', 'object_score', 'object_class')


class DataError(ValueError):
    """An annotation file cannot be used as asked; ``str(e)`` is one line for users."""


def save_annotations(path, data):
    """Write an annotation dict as a pickle (the layout PYSKL reads)."""
    with open(path, 'wb') as f:
        pickle.dump(data, f, protocol=pickle.HIGHEST_PROTOCOL)


def write_annotations(path, data):
    """
    Write ``data`` to ``path`` through a temporary file renamed into place.

    A failure (or Ctrl-C) while writing leaves nothing at ``path``: the
    importers promise that a bad run does not leave a half file behind.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f'--out {path} is a folder')
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.part')
    try:
        save_annotations(tmp, data)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def load_annotations(path):
    """
    Read a PYSKL annotation pickle (``split`` + ``annotations``), synthetic or converted.

    Pickles can run code when loaded: read only files you made or trust.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f'data file not found: {path}')
    with open(path, 'rb') as f:
        data = pickle.load(f)
    if not isinstance(data, dict) or 'annotations' not in data or 'split' not in data:
        raise DataError(f'{path} is not a PYSKL annotation file (needs "split" and '
                        '"annotations")')
    return data


def class_names_of(data):
    """Return the action names of a data set: its ``classes``, else ``class_<i>`` by label."""
    if data.get('classes'):
        return tuple(str(c) for c in data['classes'])
    top = max(int(a['label']) for a in data['annotations'])
    return tuple(f'class_{i}' for i in range(top + 1))


def split_clips(data, split):
    """Return the annotations named by ``data['split'][split]``, in that order."""
    if split not in data['split']:
        raise DataError(f'split {split!r} not in the data (has {sorted(data["split"])})')
    by_dir = {a['frame_dir']: a for a in data['annotations']}
    missing = [d for d in data['split'][split] if d not in by_dir]
    if missing:
        raise DataError(f'split {split!r} names {len(missing)} clips without annotation, '
                        f'e.g. {missing[0]!r}')
    return [by_dir[d] for d in data['split'][split]]


def check_modality(clips, modality):
    """Refuse a modality the clips cannot feed (objects asked for, none annotated)."""
    if modality == 'skeleton' or not clips:
        return
    lacking = sum(1 for c in clips if not all(k in c for k in OBJECT_FIELDS))
    if lacking:
        raise DataError(
            f'modality {modality!r} needs the per-frame object fields {OBJECT_FIELDS}, but '
            f'{lacking} of {len(clips)} clips lack them; use --modality skeleton or add '
            'object detections to the annotations')
