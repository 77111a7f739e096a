"""
Which persons of a window a model sees: the worker, everyone, or IKEA ASM's active person.

A real cell has a bystander, a passer-by or a co-worker in view every day.
Encoding everyone (``all``) puts the other person's joints into the
heatmaps and the crop box; IKEA ASM's official pose loader keeps one person
per frame, the one whose box is nearest the image centre among the large
enough ones (``active``, :func:`active_rows`), which is the bystander as
often as the worker. ``worker`` (the default, :func:`worker_rows`) keeps
the person doing the work, one track held over the whole window: the one
seen longest whose wrists are at the parts and move (and, once chosen, the
one who keeps the role unless another clearly takes over).

:data:`PERSON_SELECTIONS` names the three ways; the online window
(:func:`~skobj_ros.core.window.frames_to_clip`), ``make-dataset``, the IKEA
ASM importer and training (:class:`SelectPersons`) all select here, so a
model is trained on the persons it is run on. A checkpoint records its
choice (``trained_selection``); ``person_selection`` ``auto`` follows it.

The active rule is the loader's as written; its area threshold is in pixels
of a 1920x1080 image and scales with the image area.
"""

import math
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from skobj_ros.layout import LEFT_WRIST, RIGHT_WRIST

#: ``worker``: the person doing the work, one track per window (the default); ``all``: every
#: person (up to max_persons tracks); ``active``: one person per frame, IKEA ASM's rule.
PERSON_SELECTIONS = ('worker', 'all', 'active')
#: The selection of a checkpoint or data set that records none, and of make-dataset,
#: import-ikea-asm and train unless told otherwise.
DEFAULT_SELECTION = 'worker'
#: A person counts as seen in a frame with at least this many joints at or above the floor.
MIN_SEEN_JOINTS = 3
#: A wrist is at a part when it is within this many body sizes of an object center.
REACH = 0.35
#: The window before's worker keeps the role unless another person's work score is this many
#: times its own: the first value for a worker just chosen, growing to the second once it has
#: held the role for STICKINESS_SEC (a co-worker or a passer-by does not take over an
#: established worker on a few windows' evidence; a wrong first choice is soon corrected).
STICKINESS = (1.5, 3.0)
STICKINESS_SEC = 5.0
#: Weights of the worker score: presence x (1 + engagement x activity, activity, centrality
#: weights): hands at the parts count only as much as they move (a bystander standing by a pile
#: has still hands).
WORK_WEIGHTS = {'engagement': 2.0, 'activity': 1.0, 'centrality': 0.5}
#: A track that is never seen together with the worker's and starts within this many body
#: sizes of where the worker's was seen is the same person under a new id (stitched).
STITCH_REACH = 0.5
#: The parameter's choices: ``auto`` = what the checkpoint was trained with.
PERSON_SELECTION_CHOICES = ('auto',) + PERSON_SELECTIONS
#: Minimum box area (pixels of a 1920x1080 image) for a person to be taken as active.
MIN_BOX_AREA = 20000.0
_REFERENCE_AREA = 1920.0 * 1080.0


def person_boxes(keypoints: np.ndarray, boxes: Optional[np.ndarray] = None) -> Any:
    """
    Return boxes ``[..., 4]`` (x0, y0, x1, y1): ``boxes`` where given, else the joints' extent.

    ``keypoints`` is ``[..., V, 2]``; a joint at (0, 0) is missing (the
    package's convention) and does not widen the box. A row of ``boxes``
    holding NaN falls back to the joints too; a person without joints gets
    an all-zero box.
    """
    kp = np.asarray(keypoints, np.float64)
    present = np.asarray(kp.any(axis=-1))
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


def active_rows(keypoints: np.ndarray, valid: Any, center: Any, boxes: Optional[np.ndarray] = None,
                min_area: float = MIN_BOX_AREA) -> Any:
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


def active_person(keypoints: np.ndarray, boxes: np.ndarray, center: Any,
                  min_area: float = MIN_BOX_AREA) -> Any:
    """Return the active person's index among one frame's ``keypoints [M, V, 2]``, or None."""
    kp = np.asarray(keypoints)
    if len(kp) == 0:
        return None
    box = None if boxes is None else np.asarray(boxes, np.float64)[None]
    row = int(active_rows(kp[None], np.ones((1, len(kp)), bool), center, box, min_area)[0])
    return row


def min_area_for(img_shape: Any) -> Any:
    """Return the area threshold for an image ``(height, width)`` (the rule's, scaled)."""
    return MIN_BOX_AREA * float(img_shape[0]) * float(img_shape[1]) / _REFERENCE_AREA


def trained_selection(meta: Any) -> Any:
    """
    Return the person selection a checkpoint was trained with (the default when it does not say).

    ``train`` records it under ``provenance['dataset']``. A model trained
    before the choice existed saw the synthetic clips' persons, the worker
    nearly always alone (a bystander in 7 % of clips): the worker rule gives
    it what it saw most, and keeps a bystander out of its crop box.
    """
    dataset = (getattr(meta, 'provenance', None) or {}).get('dataset') or {}
    value = dataset.get('person_selection') if isinstance(dataset, dict) else None
    return value if value in PERSON_SELECTIONS else DEFAULT_SELECTION


def resolve_selection(setting: Any, meta: Any) -> Any:
    """Return ``setting`` with ``auto`` replaced by the checkpoint's own selection."""
    if setting == 'auto':
        return trained_selection(meta)
    if setting not in PERSON_SELECTIONS:
        raise ValueError(f'person_selection={setting!r}: must be one of '
                         f'{PERSON_SELECTION_CHOICES}')
    return setting


# --------------------------------------------------------------------------- the worker rule

def _boxes(kp: np.ndarray, ok: Any) -> Any:
    """Return per person and frame the joints' box ``[M, T, 4]`` (NaN where none is seen)."""
    low = np.where(ok[..., None], kp, np.inf).min(axis=2)
    high = np.where(ok[..., None], kp, -np.inf).max(axis=2)
    box = np.concatenate([low, high], axis=-1)
    box[~ok.any(axis=-1)] = np.nan
    return box


def work_scores(keypoint: np.ndarray, keypoint_score: np.ndarray,
                object_xy: Optional[np.ndarray] = None, object_score: Optional[np.ndarray] = None,
                img_shape: Any = None, score_floor: float = 0.0,
                object_threshold: float = 0.1) -> Tuple[Any, Any]:
    """
    Return each track's worker score over a window, ``float64 [M]``, and what it is made of.

    ``keypoint`` ``[M, T, V, 2]`` / ``keypoint_score`` ``[M, T, V]``: one row
    per track (the clip layout); ``object_xy`` ``[T, K, 2]`` and
    ``object_score`` ``[T, K]`` the window's detections (score 0: padding).
    A joint counts when its score is above 0 and at least ``score_floor``;
    a person is seen in a frame with :data:`MIN_SEEN_JOINTS` such joints;
    its size is the median larger side of its joints' box. The score is

        presence x (1 + 2 engagement x activity + activity + 0.5 centrality)

    with presence the fraction of frames it is seen, engagement the
    fraction of those in which a wrist is within :data:`REACH` sizes of an
    object scored at least ``object_threshold``, activity its mean wrist
    speed (sizes per frame) over the fastest track's (so hands at the parts
    count as much as they move), and centrality 1 at the image centre
    falling to 0 at a corner. Returns ``(score, parts)``,
    ``parts`` a dict of the four ``[M]`` terms and ``size``.
    """
    kp = np.asarray(keypoint, np.float64)
    sc = np.asarray(keypoint_score, np.float64)
    m = kp.shape[0]
    with np.errstate(invalid='ignore'):
        ok = (sc > 0) & (sc >= score_floor) & np.isfinite(kp).all(-1)
    seen = ok.sum(axis=-1) >= MIN_SEEN_JOINTS                                  # [M, T]
    box = _boxes(kp, ok & seen[..., None])
    side = np.fmax(box[..., 2] - box[..., 0], box[..., 3] - box[..., 1])
    size = np.full(m, 20.0)
    for i in range(m):
        if seen[i].any():
            size[i] = max(float(np.nanmedian(side[i][seen[i]])), 20.0)
    presence = seen.mean(axis=1) if seen.shape[1] else np.zeros(m)
    wrists = kp[:, :, [LEFT_WRIST, RIGHT_WRIST]]                               # [M, T, 2, 2]
    wrist_ok = ok[:, :, [LEFT_WRIST, RIGHT_WRIST]] & seen[..., None]
    engagement = np.zeros(m)
    if object_xy is not None and object_score is not None and np.size(object_score):
        obj = np.asarray(object_xy, np.float64)
        valid = np.asarray(object_score) >= max(object_threshold, 1e-9)          # [T, K]
        dist = np.linalg.norm(wrists[:, :, :, None] - obj[None, :, None], axis=-1)  # [M,T,2,K]
        near = (dist < REACH * size[:, None, None, None]) & valid[None, :, None] & \
            wrist_ok[..., None]
        engagement = near.any(axis=(2, 3)).sum(axis=1) / np.maximum(seen.sum(axis=1), 1)
    step = np.linalg.norm(np.diff(wrists, axis=1), axis=-1) / size[:, None, None]  # [M,T-1,2]
    pair = wrist_ok[:, 1:] & wrist_ok[:, :-1]
    speed = np.where(pair, np.minimum(step, 0.2), 0.0).sum(axis=(1, 2)) / np.maximum(
        pair.sum(axis=(1, 2)), 1)
    activity = speed / speed.max() if m and speed.max() > 0 else np.zeros(m)
    centrality = np.zeros(m)
    if img_shape is not None:
        height, width = (float(v) for v in img_shape)
        for i in np.flatnonzero(seen.any(axis=1)).tolist():
            b = box[i][seen[i]]
            cx, cy = np.median((b[:, 0] + b[:, 2]) / 2), np.median((b[:, 1] + b[:, 3]) / 2)
            off = np.hypot(cx - width / 2, cy - height / 2) / np.hypot(width / 2, height / 2)
            centrality[i] = float(np.clip(1.0 - off, 0.0, 1.0))
    w = WORK_WEIGHTS
    score = presence * (1.0 + w['engagement'] * engagement * activity
                        + w['activity'] * activity + w['centrality'] * centrality)
    return score, {'presence': presence, 'engagement': engagement, 'activity': activity,
                   'centrality': centrality, 'size': size, 'seen': seen, 'box': box}


def stickiness(held_sec: float) -> Any:
    """Return the factor the worker's score gets after holding the role ``held_sec`` seconds."""
    low, high = STICKINESS
    return low + (high - low) * min(max(float(held_sec), 0.0) / STICKINESS_SEC, 1.0)


def worker_rows(keypoint: np.ndarray, keypoint_score: np.ndarray,
                object_xy: Optional[np.ndarray] = None, object_score: Optional[np.ndarray] = None,
                img_shape: Any = None, score_floor: float = 0.0, object_threshold: float = 0.1,
                prefer: Any = None, held_sec: float = 0.0) -> Tuple[Any, Any]:
    """
    Return ``(anchor, rows)``: the worker's track and, per frame, the row the worker is in.

    The anchor is the track of the highest :func:`work_scores`; ``prefer``
    (the row of the window before's worker, who has held the role
    ``held_sec`` seconds) counts :func:`stickiness` times its score, so the
    role changes hands only on clear evidence. The window
    holds that one track; in frames where it is not seen, a track never
    seen together with it whose box centre comes within
    :data:`STITCH_REACH` sizes of the anchor's (the same person under a new
    id: a tracker's id switch) fills in. ``rows`` is ``int64 [T]``, -1
    where the worker is not seen; ``anchor`` -1 when nobody is.
    """
    kp = np.asarray(keypoint)
    t = kp.shape[1] if kp.ndim == 4 else 0
    rows = np.full(t, -1, np.int64)
    if kp.shape[0] == 0 or t == 0:
        return -1, rows
    score, parts = work_scores(kp, keypoint_score, object_xy, object_score, img_shape,
                               score_floor, object_threshold)
    if prefer is not None and 0 <= int(prefer) < len(score):
        score = score.copy()
        score[int(prefer)] *= stickiness(held_sec)
    if not score.max() > 0:
        return -1, rows
    anchor = int(np.argmax(score))
    seen, box, size = parts['seen'], parts['box'], parts['size']
    # the anchor's every frame with a joint goes in (seen or not: its few joints are still its)
    rows[np.asarray((np.asarray(keypoint_score) > 0).any(axis=-1))[anchor]] = anchor
    mid = np.stack([(box[..., 0] + box[..., 2]) / 2, (box[..., 1] + box[..., 3]) / 2], -1)
    frames = np.flatnonzero(seen[anchor])
    if not len(frames):
        return -1, rows
    for other in np.argsort(-score).tolist():
        if other == anchor or not seen[other].any() or (seen[other] & seen[anchor]).any():
            continue
        todo = seen[other] & (rows < 0)
        if not todo.any():
            continue
        first = np.flatnonzero(seen[other])
        # where the two tracks come closest in time: the anchor's nearest frame to the other's
        pairs = np.abs(frames[:, None] - first[None, :])
        i, j = np.unravel_index(np.argmin(pairs), pairs.shape)
        gap = np.linalg.norm(mid[anchor, frames[i]] - mid[other, first[j]]) / size[anchor]
        if gap <= STITCH_REACH:
            rows[todo] = other
    return anchor, rows


def select_worker(clip: Dict[str, Any], score_floor: float = 0.0, object_threshold: float = 0.1,
                  prefer: Any = None, held_sec: float = 0.0) -> Any:
    """
    Return ``clip`` with one person row, the worker's (:func:`worker_rows`), and which tracks.

    ``prefer`` is a track id (``clip['person_id']`` values, else row
    indices), the worker for the last ``held_sec`` seconds. The result
    carries ``person_track`` (the anchor's id, None when nobody is seen) and
    ``person_tracks`` (every id whose frames went in, the anchor first); the
    other person arrays are replaced.
    """
    kp = np.asarray(clip['keypoint'])
    score = np.asarray(clip['keypoint_score'])
    ids = np.asarray(clip.get('person_id', np.arange(kp.shape[0])), np.int64)
    row = None
    if prefer is not None:
        hits = np.flatnonzero(ids == int(prefer))
        row = int(hits[0]) if len(hits) else None
    anchor, rows = worker_rows(kp, score, clip.get('object_xy'), clip.get('object_score'),
                               clip.get('img_shape'), score_floor, object_threshold, row,
                               held_sec)
    out = dict(clip)
    if anchor < 0:
        out['keypoint'] = kp[:0]
        out['keypoint_score'] = score[:0]
        out['person_id'] = ids[:0]
        out['person_track'], out['person_tracks'] = None, []
        return out
    has = np.flatnonzero(rows >= 0)
    one_kp = np.zeros((1,) + kp.shape[1:], kp.dtype)
    one_score = np.zeros((1,) + score.shape[1:], score.dtype)
    one_kp[0, has] = kp[rows[has], has]
    one_score[0, has] = score[rows[has], has]
    used = [anchor] + [r for r in dict.fromkeys(rows[has].tolist()) if r != anchor]
    out['keypoint'], out['keypoint_score'] = one_kp, one_score
    out['person_id'] = ids[anchor:anchor + 1]
    out['person_track'] = int(ids[anchor])
    out['person_tracks'] = [int(ids[r]) for r in used]
    return out


def link_tracks(keypoint: np.ndarray, keypoint_score: np.ndarray, score_floor: float = 0.0,
                max_gap: int = 10) -> Tuple[Any, Any]:
    """
    Return ``(keypoint, keypoint_score)`` re-rowed into tracks, for detections without ids.

    ``keypoint`` ``[M, T, V, 2]``: row ``m`` of frame ``t`` is the ``m``-th
    detection of that frame (IKEA ASM's release, an estimator without a
    tracker). Frame by frame, each detection joins the track whose last box
    centre (seen at most ``max_gap`` frames before) is nearest, within
    :data:`STITCH_REACH` of that track's size, else starts a new one, so
    :func:`worker_rows` can hold one person over a window.
    """
    kp = np.asarray(keypoint, np.float32)
    sc = np.asarray(keypoint_score, np.float32)
    m, t = kp.shape[:2]
    ok = (sc > 0) & (sc >= score_floor)
    seen = ok.sum(axis=-1) >= MIN_SEEN_JOINTS
    box = _boxes(kp, ok & seen[..., None])
    mid = np.stack([(box[..., 0] + box[..., 2]) / 2, (box[..., 1] + box[..., 3]) / 2], -1)
    side = np.fmax(box[..., 2] - box[..., 0], box[..., 3] - box[..., 1])
    tracks: List[Any] = []  # [last frame, last mid, size, {frame: detection row}]
    for f in range(t):
        free = list(range(len(tracks)))
        for d in np.flatnonzero(seen[:, f]).tolist():
            best, best_gap = None, math.inf
            for k in free:
                last, centre, size, _ = tracks[k]
                if f - last > max_gap:
                    continue
                gap = np.linalg.norm(mid[d, f] - centre) / max(size, 20.0)
                if gap <= STITCH_REACH and gap < best_gap:
                    best, best_gap = k, gap
            if best is None:
                tracks.append([f, mid[d, f], float(side[d, f]), {f: d}])
            else:
                free.remove(best)
                tracks[best][0], tracks[best][1] = f, mid[d, f]
                tracks[best][2] = 0.8 * tracks[best][2] + 0.2 * float(side[d, f])
                tracks[best][3][f] = d
    out_kp = np.zeros((len(tracks), t) + kp.shape[2:], np.float32)
    out_sc = np.zeros((len(tracks), t) + sc.shape[2:], np.float32)
    for k, (_, _, _, members) in enumerate(tracks):
        for f, d in members.items():
            out_kp[k, f], out_sc[k, f] = kp[d, f], sc[d, f]
    return out_kp, out_sc


def select_persons(clip: Dict[str, Any], selection: str, score_floor: float = 0.0,
                   object_threshold: float = 0.1, prefer: Any = None) -> Any:
    """
    Return ``clip`` with the persons ``selection`` keeps (the one rule for every caller).

    ``worker``: :func:`select_worker`; ``active``: each frame's active person
    (:func:`active_rows`, rows walked in their order); ``all``: every row.
    The result carries ``person_track`` / ``person_tracks`` (ids of the
    rows kept; ``person_track`` None unless one track is).
    """
    if selection == 'worker':
        return select_worker(clip, score_floor, object_threshold, prefer)
    kp = np.asarray(clip['keypoint'])
    score = np.asarray(clip['keypoint_score'])
    ids = np.asarray(clip.get('person_id', np.arange(kp.shape[0])), np.int64)
    out = dict(clip)
    if selection == 'all':
        out['person_tracks'] = [int(i) for i in ids]
        out['person_track'] = int(ids[0]) if len(ids) == 1 else None
        return out
    if selection != 'active':
        raise ValueError(f'person_selection={selection!r}: must be one of {PERSON_SELECTIONS}')
    valid = (score > 0).any(axis=-1).T                                           # [T, M]
    height, width = (float(v) for v in clip['img_shape'])
    rows = active_rows(kp.transpose(1, 0, 2, 3), valid, (width / 2, height / 2),
                       min_area=min_area_for((height, width)))
    has = np.flatnonzero(rows >= 0)
    out['keypoint'] = np.zeros((int(len(has) > 0),) + kp.shape[1:], kp.dtype)
    out['keypoint_score'] = np.zeros((int(len(has) > 0),) + score.shape[1:], score.dtype)
    if len(has):
        out['keypoint'][0, has] = kp[rows[has], has]
        out['keypoint_score'][0, has] = score[rows[has], has]
    used = list(dict.fromkeys(rows[has].tolist()))
    out['person_tracks'] = [int(ids[r]) for r in used]
    out['person_track'] = out['person_tracks'][0] if len(used) == 1 else None
    out['person_id'] = ids[used[:1]]
    return out


class SelectPersons:
    """
    The person selection as an encoder transform (training and clip evaluation).

    Online the window is selected when it is cut
    (:func:`~skobj_ros.core.window.frames_to_clip`); trimmed clips and
    training windows come with every person, so training and ``evaluate``
    select here, after the shifts and with the same floor and object
    threshold the node uses.
    """

    def __init__(self, selection: str = DEFAULT_SELECTION, score_floor: float = 0.0,
                 object_threshold: float = 0.1) -> None:
        if selection not in PERSON_SELECTIONS:
            raise ValueError(f'person_selection={selection!r}: must be one of '
                             f'{PERSON_SELECTIONS}')
        self.selection = selection
        self.score_floor = float(score_floor)
        self.object_threshold = float(object_threshold)

    def __call__(self, clip: Dict[str, Any]) -> Any:
        if 'keypoint' not in clip:
            return dict(clip)
        return select_persons(clip, self.selection, self.score_floor, self.object_threshold)
