"""
Sliding window of recent skeleton frames and its conversion to a clip.

The recognizer classifies the last ``window_sec`` seconds of motion, so the
window is defined by stamps, not by a frame count: detector frame rates
vary and frames get dropped.  :func:`frames_to_clip` turns a window (after
synchronization with objects) into the clip dict the encoder consumes.
"""

import bisect
from typing import Any, List, Tuple

import numpy as np

from skobj_ros.core.persons import active_rows, min_area_for, PERSON_SELECTIONS, select_worker
from skobj_ros.messages.frames import Frame


class SlidingWindow:
    """
    Stamp-ordered skeleton frames covering at most ``window_sec`` seconds.

    A stamp more than ``reset_backwards_sec`` older than the newest means the
    source restarted (bag loop, clock reset) and empties the window; smaller
    reorderings are inserted in place and an exactly repeated stamp replaces
    the older frame.  ``max_frames`` bounds memory should stamps be dense.
    """

    def __init__(self, window_sec: float = 2.0, max_frames: int = 512,
                 reset_backwards_sec: float = 1.0) -> None:
        if window_sec <= 0 or max_frames < 1 or reset_backwards_sec < 0:
            raise ValueError('need window_sec > 0, max_frames >= 1, reset_backwards_sec >= 0')
        self._window_sec = float(window_sec)
        self.max_frames = int(max_frames)
        self.reset_backwards_sec = float(reset_backwards_sec)
        self.clear()

    def clear(self) -> None:
        """Drop every frame and the arrival bookkeeping."""
        self._stamps: List[float] = []
        self._frames: List[Any] = []
        #: Arrival time (``received``) of the most recent push, None before any.
        self.newest_received = None

    def __len__(self) -> Any:
        return len(self._stamps)

    @property
    def window_sec(self) -> Any:
        """Seconds of history kept; shortening it at runtime trims at once."""
        return self._window_sec

    @window_sec.setter
    def window_sec(self, value: Any) -> None:
        if value <= 0:
            raise ValueError(f'window_sec must be > 0, got {value!r}')
        self._window_sec = float(value)
        self._trim()

    def _trim(self) -> None:
        if not self._stamps:
            return
        cut = bisect.bisect_left(self._stamps, self._stamps[-1] - self._window_sec)
        cut = max(cut, len(self._stamps) - self.max_frames)
        if cut > 0:
            del self._stamps[:cut]
            del self._frames[:cut]

    @property
    def newest_stamp(self) -> Any:
        """Largest stamp in the window, or None when it is empty."""
        return self._stamps[-1] if self._stamps else None

    def span(self) -> Any:
        """Return the seconds between the oldest and the newest frame (0 when < 2 frames)."""
        return self._stamps[-1] - self._stamps[0] if self._stamps else 0.0

    def frames(self) -> Any:
        """Return the frames in stamp order (a new list)."""
        return list(self._frames)

    def push(self, skeletons: Any) -> Any:
        """
        Add one skeleton frame; return why the window was emptied, or None.

        The reason is ``'backwards'`` for a restarted source and ``'gap'``
        when the new frame is more than ``window_sec`` after every frame held
        (a detector outage): both mean the window restarts from this frame.
        """
        stamp = float(skeletons.stamp)
        reason = None
        newest = self._stamps[-1] if self._stamps else None
        if newest is not None and stamp < newest - self.reset_backwards_sec:
            self._stamps.clear()
            self._frames.clear()
            reason = 'backwards'
        elif newest is not None and stamp - newest > self.window_sec:
            reason = 'gap'
        self.newest_received = skeletons.received
        i = bisect.bisect_left(self._stamps, stamp)
        if i < len(self._stamps) and self._stamps[i] == stamp:
            self._frames[i] = skeletons
        else:
            self._stamps.insert(i, stamp)
            self._frames.insert(i, skeletons)
        self._trim()
        return reason


def window_start(stamps: Any, end: Any, window_sec: float) -> Any:
    """
    Return the index of the first of stamp-sorted ``stamps`` inside the window ending at ``end``.

    A window holds the frames stamped in ``[end - window_sec, end]`` (both
    ends inclusive, with float tolerance). The node and ``make-dataset``'s
    training windows cut through here, so both cut the same frames.
    """
    return bisect.bisect_left(stamps, end - window_sec - 1e-9)


def _skeletons_of(frame: Any) -> Any:
    return frame.skeletons if isinstance(frame, Frame) else frame


def frames_to_clip(frames: Any, num_joints: int = 17, img_shape: Any = (1080, 1920),
                   max_persons: int = 8, person_selection: str = 'all', score_floor: float = 0.0,
                   object_threshold: float = 0.1, prefer: Any = None,
                   held_sec: float = 0.0) -> Any:
    """
    Return the clip dict of a window of frames (Frame, or Skeletons for no objects).

    Person rows are the sorted union of the person ids in the window, so a
    track keeps its row across frames; a person absent from a frame has
    score 0 there.  With more than ``max_persons`` ids the ones present in
    the most frames are kept (ties: smaller id), because briefly seen ids are
    usually spurious detections.  ``person_selection='worker'`` keeps one
    track of those, the worker's (:func:`~skobj_ros.core.persons.worker_rows`:
    joints below ``score_floor`` and objects below ``object_threshold`` do
    not count; ``prefer`` is the track id that was the worker for the last
    ``held_sec`` seconds);
    ``'active'`` keeps each frame's active person (IKEA ASM's rule), whoever
    it is.  ``K`` is the most object instances of any frame; a frame with
    ``objects`` None or empty is all padding (score 0, class -1).  A window
    with no persons gives ``M = 0``.  ``person_tracks`` lists the track ids
    encoded and ``person_track`` is the worker's id (``worker``; None
    otherwise, and when nobody is seen).
    """
    skeletons = [_skeletons_of(f) for f in frames]
    objects = [f.objects if isinstance(f, Frame) else None for f in frames]
    t = len(skeletons)
    counts = np.fromiter((s.num_persons for s in skeletons), dtype=np.int64, count=t)
    for s in skeletons:
        if s.keypoints.shape[1:] != (num_joints, 2) or s.scores.shape[1:] != (num_joints,):
            raise ValueError(f'frame at {s.stamp} has keypoints {s.keypoints.shape}, '
                             f'scores {s.scores.shape}; expected {num_joints} joints')
    if person_selection not in PERSON_SELECTIONS:
        raise ValueError(f'person_selection={person_selection!r}: must be one of '
                         f'{PERSON_SELECTIONS}')

    sizes = np.fromiter((0 if o is None else o.num_objects for o in objects),
                        dtype=np.int64, count=t)
    k = int(sizes.max()) if t else 0
    object_xy = np.zeros((t, k, 2), np.float32)
    object_score = np.zeros((t, k), np.float32)
    object_class = np.full((t, k), -1, np.int64)
    if k:
        present = [o for o in objects if o is not None and o.num_objects]
        frame_idx = np.repeat(np.arange(t), sizes)
        slot = np.arange(frame_idx.size) - np.repeat(np.cumsum(sizes) - sizes, sizes)
        object_xy[frame_idx, slot] = np.concatenate([o.xy for o in present])
        object_score[frame_idx, slot] = np.concatenate([o.scores for o in present])
        object_class[frame_idx, slot] = np.concatenate([o.class_ids for o in present])
    clip = {
        'object_xy': object_xy,
        'object_score': object_score,
        'object_class': object_class,
        'img_shape': (int(img_shape[0]), int(img_shape[1])),
        'total_frames': t,
    }
    if person_selection == 'active':
        clip['keypoint'], clip['keypoint_score'], ids = _active_person(skeletons, counts,
                                                                       num_joints, img_shape)
        clip['person_tracks'], clip['person_track'] = ids, None
        return clip
    clip['keypoint'], clip['keypoint_score'], ids = _tracked_persons(skeletons, counts,
                                                                     num_joints, max_persons)
    if person_selection == 'worker':
        clip['person_id'] = ids
        clip = select_worker(clip, score_floor, object_threshold, prefer, held_sec)
        del clip['person_id']
        return clip
    clip['person_tracks'], clip['person_track'] = [int(i) for i in ids], None
    return clip


def _tracked_persons(skeletons: Any, counts: Any, num_joints: int,
                     max_persons: int) -> Tuple[Any, Any, Any]:
    """Return ``keypoint [M, T, V, 2]``, ``keypoint_score [M, T, V]``, ids ``[M]``: row = track."""
    t = len(skeletons)
    total = int(counts.sum())
    if not total:
        return (np.zeros((0, t, num_joints, 2), np.float32),
                np.zeros((0, t, num_joints), np.float32), np.zeros(0, np.int64))
    ids = np.concatenate([np.asarray(s.persons, dtype=np.int64) for s in skeletons])
    kps = np.concatenate([s.keypoints for s in skeletons]).astype(np.float32, copy=False)
    scs = np.concatenate([s.scores for s in skeletons]).astype(np.float32, copy=False)
    frame_of = np.repeat(np.arange(t), counts)
    unique, seen = np.unique(ids, return_counts=True)
    if unique.size > max_persons:
        order = np.lexsort((unique, -seen))
        unique = np.sort(unique[order[:max_persons]])
    rows = np.searchsorted(unique, ids)
    keep = (rows < unique.size) & (unique[np.minimum(rows, unique.size - 1)] == ids)
    keypoint = np.zeros((unique.size, t, num_joints, 2), np.float32)
    keypoint_score = np.zeros((unique.size, t, num_joints), np.float32)
    keypoint[rows[keep], frame_of[keep]] = kps[keep]
    keypoint_score[rows[keep], frame_of[keep]] = scs[keep]
    return keypoint, keypoint_score, unique


def _active_person(skeletons: Any, counts: Any, num_joints: int,
                   img_shape: Any) -> Tuple[Any, Any, Any]:
    """
    Return ``keypoint [1, T, V, 2]``, ``keypoint_score [1, T, V]``: each frame's active one.

    The third value lists the track ids chosen, first seen first.
    """
    t = len(skeletons)
    total = int(counts.sum())
    if not total:
        return (np.zeros((0, t, num_joints, 2), np.float32),
                np.zeros((0, t, num_joints), np.float32), [])
    m = int(counts.max())
    frame_of = np.repeat(np.arange(t), counts)
    slot = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    kp = np.zeros((t, m, num_joints, 2), np.float32)
    sc = np.zeros((t, m, num_joints), np.float32)
    valid = np.zeros((t, m), bool)
    kp[frame_of, slot] = np.concatenate([s.keypoints for s in skeletons])
    sc[frame_of, slot] = np.concatenate([s.scores for s in skeletons])
    valid[frame_of, slot] = True
    center = (float(img_shape[1]) / 2.0, float(img_shape[0]) / 2.0)
    rows = active_rows(kp, valid, center, min_area=min_area_for(img_shape))
    has = np.flatnonzero(rows >= 0)
    keypoint = np.zeros((1, t, num_joints, 2), np.float32)
    keypoint_score = np.zeros((1, t, num_joints), np.float32)
    keypoint[0, has] = kp[has, rows[has]]
    keypoint_score[0, has] = sc[has, rows[has]]
    chosen = [int(np.asarray(skeletons[f].persons)[rows[f]]) for f in has.tolist()]
    return keypoint, keypoint_score, list(dict.fromkeys(chosen))
