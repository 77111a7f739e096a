"""
Which persons of a frame a model sees: everyone, or the one active worker.

IKEA ASM's official pose loader keeps one person per frame (the "active"
person: the one whose box is nearest the image centre among the large
enough ones), while the node encodes up to ``max_persons`` tracks. A model
trained on one of these and run on the other sees a bystander it never saw,
or loses one it learned from. :data:`PERSON_SELECTIONS` names the two ways;
the IKEA ASM importer, ``make-dataset`` and the online window all select
through :func:`active_rows`, so training and recognition apply the same rule.

The rule is the loader's as written (see :func:`active_rows`); its area
threshold is in pixels of a 1920x1080 image and scales with the image area.
"""

import math

import numpy as np

#: ``all``: every person (up to max_persons tracks); ``active``: one person per frame.
PERSON_SELECTIONS = ('all', 'active')
#: The parameter's choices: ``auto`` = what the checkpoint was trained with.
PERSON_SELECTION_CHOICES = ('auto',) + PERSON_SELECTIONS
#: Minimum box area (pixels of a 1920x1080 image) for a person to be taken as active.
MIN_BOX_AREA = 20000.0
_REFERENCE_AREA = 1920.0 * 1080.0


def person_boxes(keypoints, boxes=None):
    """
    Return boxes ``[..., 4]`` (x0, y0, x1, y1): ``boxes`` where given, else the joints' extent.

    ``keypoints`` is ``[..., V, 2]``; a joint at (0, 0) is missing (the
    package's convention) and does not widen the box. A row of ``boxes``
    holding NaN falls back to the joints too; a person without joints gets
    an all-zero box.
    """
    kp = np.asarray(keypoints, np.float64)
    present = kp.any(axis=-1)
    big = np.where(present[..., None], kp, np.inf)
    small = np.where(present[..., None], kp, -np.inf)
    extent = np.concatenate([big.min(axis=-2), small.max(axis=-2)], axis=-1)
    extent[~present.any(axis=-1)] = 0.0
    if boxes is None:
        return extent
    out = np.array(boxes, np.float64, copy=True)
    bad = np.isnan(out).any(axis=-1)
    out[bad] = extent[bad]
    return out


def active_rows(keypoints, valid, center, boxes=None, min_area=MIN_BOX_AREA):
    """
    Return the row of the active person of each frame, ``int64 [T]`` (-1: nobody).

    ``keypoints`` ``[T, M, V, 2]`` holds each frame's persons in the order
    the detector listed them, ``valid`` ``[T, M]`` which rows are persons.
    IKEAPoseActionVideoClipDataset.get_active_person, as written: walking the
    people in order, a person whose box centre is nearer ``center`` than the
    best so far becomes the candidate; it is taken (and sets the distance to
    beat) only if its box area exceeds ``min_area``. If none is large
    enough the last candidate is kept (the code keeps the last, though its
    comment says "the closest"); a lone person is kept whatever its box.
    Vectorized over frames; the walk over persons is the rule's own order.
    """
    valid = np.asarray(valid, bool)
    t, m = valid.shape
    box = person_boxes(keypoints, boxes)
    area = (box[..., 2] - box[..., 0]) * (box[..., 3] - box[..., 1])
    mid_x = (box[..., 0] + box[..., 2]) / 2 - float(center[0])
    mid_y = (box[..., 1] + box[..., 3]) / 2 - float(center[1])
    dist = np.hypot(mid_x, mid_y)
    chosen = np.full(t, -1, np.int64)
    candidate = np.full(t, -1, np.int64)
    best = np.full(t, math.inf)
    for i in range(m):
        nearer = valid[:, i] & (dist[:, i] < best)
        candidate[nearer] = i
        take = nearer & (area[:, i] > min_area)
        chosen[take] = i
        best[take] = dist[take, i]
    lone = valid.sum(axis=1) == 1
    first = np.argmax(valid, axis=1)
    out = np.where(chosen >= 0, chosen, candidate)
    out[lone] = first[lone]
    return out


def active_person(keypoints, boxes, center, min_area=MIN_BOX_AREA):
    """Return the active person's index among one frame's ``keypoints [M, V, 2]``, or None."""
    kp = np.asarray(keypoints)
    if len(kp) == 0:
        return None
    box = None if boxes is None else np.asarray(boxes, np.float64)[None]
    row = int(active_rows(kp[None], np.ones((1, len(kp)), bool), center, box, min_area)[0])
    return row


def min_area_for(img_shape):
    """Return the area threshold for an image ``(height, width)`` (the rule's, scaled)."""
    return MIN_BOX_AREA * float(img_shape[0]) * float(img_shape[1]) / _REFERENCE_AREA


def trained_selection(meta):
    """
    Return the person selection a checkpoint was trained with (``all`` when it does not say).

    ``train`` records the data set's choice under ``provenance['dataset']``;
    models trained before the choice existed (the bundled ones, whose
    synthetic clips hold bystanders) saw every person.
    """
    dataset = (getattr(meta, 'provenance', None) or {}).get('dataset') or {}
    value = dataset.get('person_selection') if isinstance(dataset, dict) else None
    return value if value in PERSON_SELECTIONS else 'all'


def resolve_selection(setting, meta):
    """Return ``setting`` with ``auto`` replaced by the checkpoint's own selection."""
    if setting == 'auto':
        return trained_selection(meta)
    if setting not in PERSON_SELECTIONS:
        raise ValueError(f'person_selection={setting!r}: must be one of '
                         f'{PERSON_SELECTION_CHOICES}')
    return setting
