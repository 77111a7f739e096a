"""
What a real camera pipeline does to the inputs: the shifts ``perturb`` applies and training draws.

A model trained and scored on one clean synthetic pipeline learns nothing
about pose noise, joints an estimator publishes with a low score where it
saw nothing, a bystander, a passer-by, a co-worker, missed or false
objects, another frame rate or camera. Each of those is a :class:`Shift`
here: a small callable over a clip dict (the encoder's layout: ``keypoint``
``[M, T, V, 2]``, ``keypoint_score`` ``[M, T, V]``, ``object_xy``
``[U, K, 2]``, ``object_score`` / ``object_class`` ``[U, K]``,
``img_shape``, ``total_frames``) with its strength ``value`` fixed at
construction and its randomness drawn from the generator it is called with.
A shift returns a new dict and never writes into the arrays it was given.

Two callers, one implementation:

* ``perturb`` (:mod:`skobj_ros.bags.perturb`) reads a whole bag into one
  such clip, with ``stamp`` (seconds, ``[T]``), ``person_id`` (track id of
  each row) and, when objects have their own timeline, ``object_stamp``
  (``[U]``), applies the shifts asked for and writes the bag back (the
  ground truth untouched);
* training (:class:`RandomShifts`, built by
  :func:`~skobj_ros.encoding.pipeline_for` with ``augment``) draws each
  shift with a probability, at a strength from its training range, on
  every training window, before the person selection and the encoder.

A clip without ``stamp`` is a window at :data:`FPS`; ``person_id``
defaults to the row index. Missing joints are score 0 at (0, 0), the
package's convention. Body size, the unit of the pose shifts, is each
person's median (over the frames it is seen) of the larger side of its
joints' box.
"""

from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from skobj_ros.layout import IKEA_OBJECT_CLASSES, LEFT_WRIST, RIGHT_WRIST

#: Frame rate of a clip that carries no stamps (the synthetic windows').
FPS = 25.0
#: Scores of the joints an always-17 estimator publishes where it saw nothing.
LOW_SCORE_RANGE = (0.01, 0.3)
#: Scores of false object detections.
FALSE_OBJECT_SCORES = (0.1, 0.6)
#: Per-frame arrays a stream clip may carry beside the encoder's (skeleton frames, object
#: frames): stamps in seconds and nanoseconds, log times; shifts that drop frames keep them in
#: step.
FRAME_KEYS = ('stamp', 'stamp_ns', 'log_ns')
OBJECT_FRAME_KEYS = ('object_stamp', 'object_stamp_ns', 'object_log_ns')
#: A body size for a person too small to measure, pixels.
_MIN_SIZE = 20.0


# --------------------------------------------------------------------------- clip helpers

def _persons(clip: Dict[str, Any]) -> Tuple[Any, Any]:
    kp = np.asarray(clip['keypoint'], np.float32)
    score = np.asarray(clip['keypoint_score'], np.float32)
    return kp, score


def _shape(clip: Dict[str, Any]) -> Tuple[Any, Any]:
    height, width = (int(v) for v in clip['img_shape'])
    return height, width


def frame_times(clip: Dict[str, Any]) -> Any:
    """Return the seconds of each skeleton frame: ``stamp``, else frame index / :data:`FPS`."""
    if 'stamp' in clip:
        return np.asarray(clip['stamp'], np.float64)
    return np.arange(int(clip['total_frames'])) / FPS


def _object_times(clip: Dict[str, Any]) -> Any:
    if 'object_stamp' in clip:
        return np.asarray(clip['object_stamp'], np.float64)
    return frame_times(clip)


def object_frame_of(clip: Dict[str, Any]) -> Any:
    """Return, per skeleton frame, the index of the object frame nearest in time."""
    times, obj = frame_times(clip), _object_times(clip)
    if 'object_stamp' not in clip:
        return np.arange(len(times))
    if not len(obj):
        return np.full(len(times), -1)
    right = np.clip(np.searchsorted(obj, times), 0, len(obj) - 1)
    left = np.maximum(right - 1, 0)
    return np.where(np.abs(obj[left] - times) <= np.abs(obj[right] - times), left, right)


def person_ids(clip: Dict[str, Any]) -> Any:
    """Return the track id of each person row (``person_id``, else the row index)."""
    if 'person_id' in clip:
        return np.asarray(clip['person_id'], np.int64)
    return np.arange(np.shape(clip['keypoint'])[0], dtype=np.int64)


def seen(score: Any) -> Any:
    """Return ``[M, T]``: whether each person has any joint with a score above 0 in each frame."""
    return (np.asarray(score) > 0).any(axis=-1)


def body_sizes(kp: np.ndarray, score: Any) -> Any:
    """Return each person's body size ``[M]``: the median larger side of its joints' box."""
    kp, score = np.asarray(kp, np.float64), np.asarray(score)
    ok = (score > 0)[..., None]
    low = np.where(ok, kp, np.inf).min(axis=2)
    high = np.where(ok, kp, -np.inf).max(axis=2)
    side = (high - low).max(axis=-1)                                   # [M, T]
    present = seen(score)
    out = np.full(kp.shape[0], _MIN_SIZE)
    for m in range(kp.shape[0]):
        if present[m].any():
            out[m] = max(float(np.median(side[m, present[m]])), _MIN_SIZE)
    return out


def _with_rows(clip: Dict[str, Any], kp: Any, score: Any, ids: Any) -> Any:
    """Return ``clip`` with person rows ``kp [N, T, V, 2]`` / ``score`` / ``ids`` appended."""
    out = dict(clip)
    if not len(kp):
        return out
    base_kp, base_score = _persons(clip)
    out['keypoint'] = np.concatenate([base_kp, np.asarray(kp, np.float32)])
    out['keypoint_score'] = np.concatenate([base_score, np.asarray(score, np.float32)])
    out['person_id'] = np.concatenate([person_ids(clip), np.asarray(ids, np.int64)])
    return out


def _new_ids(clip: Dict[str, Any], count: int) -> Any:
    ids = person_ids(clip)
    first = int(ids.max()) + 1 if ids.size else 0
    return np.arange(first, first + count, dtype=np.int64)


def _with_objects(clip: Dict[str, Any], xy: np.ndarray, score: Any, cls: Any) -> Any:
    """Return ``clip`` with detections ``[U, E]`` added to each object frame (score 0 = none)."""
    out = dict(clip)
    xy, score, cls = (np.asarray(xy, np.float32), np.asarray(score, np.float32),
                      np.asarray(cls, np.int64))
    keep = (score > 0).any(axis=0)
    if not keep.any():
        return out
    xy, score, cls = xy[:, keep], score[:, keep], np.where(score[:, keep] > 0, cls[:, keep], -1)
    out['object_xy'] = np.concatenate([np.asarray(clip['object_xy'], np.float32), xy], axis=1)
    out['object_score'] = np.concatenate([np.asarray(clip['object_score'], np.float32),
                                          np.where(cls >= 0, score, 0.0)], axis=1)
    out['object_class'] = np.concatenate([np.asarray(clip['object_class'], np.int64), cls],
                                         axis=1)
    return out


def _inside(xy: np.ndarray, shape: Any) -> Any:
    height, width = shape
    return np.clip(xy, 0.0, [width - 1.0, height - 1.0])


def _slow_noise(rng: Any, times: Any, shape: Any, rms: Any, fmax: float = 0.5) -> Any:
    """Band-limited noise ``[*shape, T]`` below ``fmax`` Hz with RMS about ``rms``."""
    k = 3
    f = rng.uniform(0.05, fmax, size=shape + (k,))
    phase = rng.uniform(0.0, 2 * np.pi, size=shape + (k,))
    wave = np.sin(2 * np.pi * f[..., None] * times + phase[..., None]).sum(axis=-2)
    return wave * (rms / np.sqrt(k / 2.0))


def _main_row(score: Any) -> Any:
    present = seen(score)
    return int(np.argmax(present.sum(axis=1))) if present.any() else None


#: A posture whose box is smaller than this (pixels; one joint seen in its best frame) is no
#: body to copy: the shifts that place another person from it leave the clip as it is.
MIN_POSTURE_PX = 4.0


def _posture(kp: np.ndarray, score: Any, row: Any) -> Tuple[Any, Any, Any]:
    """
    Return ``(joints [V, 2] about the box's bottom centre, scores [V], size)`` of a standing pose.

    The frame of person ``row`` whose box is tallest for its width among the
    frames with most joints seen: an upright pose of that camera's view.
    """
    count = (score[row] > 0).sum(axis=-1)
    frames = np.flatnonzero(count >= max(1, int(0.7 * count.max())))
    ok = score[row, frames] > 0
    low = np.where(ok[..., None], kp[row, frames], np.inf).min(axis=1)
    high = np.where(ok[..., None], kp[row, frames], -np.inf).max(axis=1)
    side = np.maximum(high - low, 1.0)
    t = int(frames[np.argmax(side[:, 1] / side[:, 0])])
    ok = score[row, t] > 0
    box_low = kp[row, t][ok].min(axis=0)
    box_high = kp[row, t][ok].max(axis=0)
    anchor = np.array([(box_low[0] + box_high[0]) / 2, box_high[1]])
    joints = np.where(ok[:, None], kp[row, t] - anchor, 0.0)
    return joints, np.where(ok, score[row, t], 0.0), float(max(box_high - box_low))


def _worker_place(kp: np.ndarray, score: Any, row: Any) -> Tuple[Any, Any]:
    """Return the median ``(centre x, bottom y)`` of person ``row``'s box over its frames."""
    ok = score[row] > 0
    present = ok.any(axis=-1)
    xs = np.where(ok, kp[row, ..., 0], np.nan)[present]
    ys = np.where(ok, kp[row, ..., 1], np.nan)[present]
    cx = (np.nanmin(xs, axis=1) + np.nanmax(xs, axis=1)) / 2
    return float(np.median(cx)), float(np.median(np.nanmax(ys, axis=1)))


def _side_inside(x: Any, offset: Any, width: int, prefer: Any) -> Any:
    """Return +1 or -1: the side of ``x`` whose ``offset`` stays in the image, ``prefer`` first."""
    for side in (prefer, -prefer):
        if 0 <= x + side * offset <= width:
            return side
    return prefer


def _score_jitter(rng: Any, scores: np.ndarray, shape: Any) -> Any:
    out = scores * rng.uniform(0.9, 1.05) + rng.normal(0.0, 0.04, size=shape)
    return np.where(scores > 0, np.clip(out, 0.05, 0.99), 0.0)


# --------------------------------------------------------------------------- the shifts

class Shift:
    """
    One change a camera pipeline makes, at strength ``value`` (None: the default).

    Subclasses set ``name``, ``default``, ``bounds`` (inclusive; ``low_open``
    excludes the low end), ``text`` (the help line, ``{default}`` filled in) and
    ``train_range`` (the strengths :class:`RandomShifts` draws from), and
    implement :meth:`apply`.
    """

    name = ''
    default = 0.0
    bounds = (0.0, 1.0)
    low_open = False
    text = ''
    train_range = (0.0, 1.0)
    integer = False

    def __init__(self, value: Any = None) -> None:
        self.value = self.check(self.default if value is None else value)

    @classmethod
    def parse(cls, text: str) -> Any:
        """Return the shift of ``VALUE`` text (ValueError naming the shift on a bad one)."""
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f'{cls.name}:{text}: {cls.name} takes a number') from None
        return cls(value)

    @classmethod
    def check(cls, value: Any) -> Any:
        """Return ``value`` if it is in range, else raise ValueError naming the shift."""
        low, high = cls.bounds
        ok = np.isfinite(value) and (low < value if cls.low_open else low <= value) \
            and value <= high
        if cls.integer:
            ok = ok and float(value) == int(value)
        if not ok:
            kind = 'an integer' if cls.integer else 'a number'
            lower = '(' if cls.low_open else '['
            raise ValueError(f'{cls.name}:{value:g}: must be {kind} in {lower}{low:g}, {high:g}]')
        return int(value) if cls.integer else float(value)

    @classmethod
    def describe(cls) -> Any:
        """Return the help line: ``name[:VALUE]  what it does (default ...)``."""
        return cls.text.format(default=cls.default)

    @classmethod
    def draw(cls, rng: Any) -> Any:
        """Return a strength for training, from ``train_range``."""
        low, high = cls.train_range
        value = rng.uniform(low, high)
        return int(round(value)) if cls.integer else float(value)

    @property
    def spec(self) -> str:
        """Return ``name:value``, the text that makes this shift again."""
        return f'{self.name}:{self.value:g}'

    def params(self) -> Dict[str, Any]:
        """Return recognizer parameters a bag with this shift needs (the camera's size)."""
        return {}

    def __call__(self, clip: Dict[str, Any], rng: Any) -> Any:
        """Return the shifted clip (a new dict; the given arrays are not written)."""
        if np.shape(clip['keypoint'])[1] == 0:
            return dict(clip)
        return self.apply(dict(clip), np.random.default_rng(rng))

    def apply(self, clip: Dict[str, Any], rng: Any) -> None:
        """Shift ``clip`` (a fresh dict whose arrays must still not be written)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f'{type(self).__name__}({self.value!r})'


def _model_person(clip: Dict[str, Any]) -> Optional[Tuple[Any, Any, Any, float, Any]]:
    """
    Return ``((height, width), joints, scores, size, (centre x, bottom y))`` of the worker's pose.

    What the shifts that add another person copy him from (:func:`_posture`,
    :func:`_worker_place`); None when nobody is seen or his box is below
    :data:`MIN_POSTURE_PX`: no body to copy, the clip stays as it is.
    """
    kp, score = _persons(clip)
    row = _main_row(score)
    if row is None:
        return None
    joints, scores, size = _posture(kp, score, row)
    if size < MIN_POSTURE_PX:
        return None
    return _shape(clip), joints, scores, size, _worker_place(kp, score, row)


class Bystander(Shift):
    """Idle persons standing beside the worker, toward the image centre first."""

    name, default, bounds, integer = 'bystander', 1, (1, 8), True
    text = ('bystander[:N]  N idle persons standing beside the worker, the first toward the '
            'image centre (default {default})')
    train_range = (1, 2)

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        model = _model_person(clip)
        if model is None:
            return clip
        (height, width), joints, scores, size, (cx, bottom) = model
        times = frame_times(clip)
        toward = 1.0 if width / 2 >= cx else -1.0
        rows_kp, rows_score = [], []
        for k in range(self.value):
            offset = (0.7 + 0.35 * k) * size * rng.uniform(0.9, 1.2)
            side = _side_inside(cx, offset, width, toward if k % 2 == 0 else -toward)
            scale = rng.uniform(0.85, 1.1)
            place = np.array([cx + side * offset, bottom + rng.uniform(-0.1, 0.1) * size])
            sway = _slow_noise(rng, times, (2,), 0.02 * size, fmax=0.3).T        # [T, 2]
            jitter = _slow_noise(rng, times, (len(joints), 2), 0.01 * size)      # [V, 2, T]
            pts = place + scale * joints + sway[:, None] + jitter.transpose(2, 0, 1)
            rows_kp.append(np.where(scores[:, None] > 0, _inside(pts, (height, width)), 0.0))
            rows_score.append(_score_jitter(rng, scores, pts.shape[:2]))
        return _with_rows(clip, rows_kp, rows_score, _new_ids(clip, self.value))


class PasserBy(Shift):
    """A person walking across the image every ``value`` seconds."""

    name, default, bounds, low_open = 'passer-by', 10.0, (1.0, 600.0), False
    text = 'passer-by[:S]  a person walks across the image every S seconds (default {default})'
    train_range = (2.0, 8.0)

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        model = _model_person(clip)
        if model is None:
            return clip
        (height, width), joints, scores, size, (_, bottom) = model
        times = frame_times(clip)
        speed = 0.8 * size                     # about 1.4 m/s for a 1.75 m person
        span = (width + size) / speed          # seconds to cross
        starts = np.arange(times[0] - rng.uniform(0.0, self.value), times[-1], self.value)
        rows_kp, rows_score = [], []
        for start in starts:
            on = (times >= start) & (times <= start + span)
            if not on.any():
                continue
            direction = 1.0 if rng.random() < 0.5 else -1.0
            scale = rng.uniform(0.85, 1.0)
            x = -0.5 * size + speed * (times - start)
            x = x if direction > 0 else width - x
            y = bottom - rng.uniform(0.05, 0.2) * size
            phase = 2 * np.pi * 1.8 * (times - start)
            pts = np.zeros((len(times), len(joints), 2))
            pts[:] = scale * joints
            swing = 0.12 * size * np.sin(phase)
            for joint, amount in ((9, 1.0), (10, -1.0), (7, 0.5), (8, -0.5), (15, -1.2),
                                  (16, 1.2), (13, -0.6), (14, 0.6)):
                pts[:, joint, 0] += amount * swing
            pts[..., 0] += x[:, None]
            pts[..., 1] += y
            here = on[:, None] & (scores[None] > 0)
            rows_kp.append(np.where(here[..., None], _inside(pts, (height, width)), 0.0))
            rows_score.append(np.where(here, _score_jitter(rng, scores, pts.shape[:2]), 0.0))
        if not rows_kp:
            return clip
        return _with_rows(clip, rows_kp, rows_score, _new_ids(clip, len(rows_kp)))


class CoWorker(Shift):
    """A second person handling parts beside the worker, for a fraction of the time."""

    name, default, bounds, low_open = 'co-worker', 0.5, (0.0, 1.0), True
    text = ('co-worker[:F]  a second person handling parts beside the worker (his own motion and '
            'parts from another moment) for a fraction F of the time, in 8-16 s visits '
            '(default {default})')
    train_range = (1.0, 1.0)

    def _visits(self, times: Any, rng: Any) -> Any:
        """Return ``[(start, end)]`` seconds: visits of 8-16 s covering about ``value``."""
        duration = times[-1] - times[0]
        if duration < 8.0 or self.value >= 1.0:
            return [(times[0], times[-1])]
        out, t = [], times[0] + rng.exponential(12.0 * (1.0 - self.value) / self.value)
        while t < times[-1]:
            length = rng.uniform(8.0, 16.0)
            out.append((t, t + length))
            t += length + rng.exponential(12.0 * (1.0 - self.value) / self.value)
        return out

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        kp, score = _persons(clip)
        row = _main_row(score)
        if row is None:
            return clip
        height, width = _shape(clip)
        size = float(body_sizes(kp[row:row + 1], score[row:row + 1])[0])
        cx, _ = _worker_place(kp, score, row)
        times = frame_times(clip)
        n = len(times)
        source = (np.arange(n) + n // 2) % n           # the worker half the stream away
        obj_of = object_frame_of(clip)
        obj_xy = np.asarray(clip['object_xy'], np.float32)
        obj_score = np.asarray(clip['object_score'], np.float32)
        obj_cls = np.asarray(clip['object_class'], np.int64)
        rows_kp, rows_score = [], []
        u = obj_xy.shape[0]
        add_xy = np.zeros((u, 0, 2), np.float32)
        add_score = np.zeros((u, 0), np.float32)
        add_cls = np.zeros((u, 0), np.int64)
        for start, end in self._visits(times, rng):
            on = (times >= start) & (times <= end)
            offset = rng.uniform(0.9, 1.4) * size
            side = _side_inside(cx, offset, width, 1.0 if rng.random() < 0.5 else -1.0)
            shift = np.array([side * offset, rng.uniform(-0.15, 0.15) * size], np.float32)
            src_kp, src_score = kp[row, source], score[row, source]
            here = on[:, None] & (src_score > 0)
            moved = _inside(src_kp + shift, (height, width))
            rows_kp.append(np.where(here[..., None], moved, 0.0))
            rows_score.append(np.where(here, src_score, 0.0))
            # the parts in his hands: detections near the source frame's wrists, moved with him
            if obj_xy.shape[1] and u:
                frames = np.flatnonzero(on & (obj_of >= 0))
                src_obj = obj_of[source[frames]]
                wrists = src_kp[frames][:, [LEFT_WRIST, RIGHT_WRIST]]
                wrist_ok = src_score[frames][:, [LEFT_WRIST, RIGHT_WRIST]] > 0
                dist = np.linalg.norm(obj_xy[src_obj][:, :, None] - wrists[:, None], axis=-1)
                near = ((dist < 0.3 * size) & wrist_ok[:, None]).any(-1) & \
                    (obj_score[src_obj] > 0)
                xy = np.zeros((u,) + obj_xy.shape[1:], np.float32)
                sc = np.zeros((u, obj_xy.shape[1]), np.float32)
                cl = np.full((u, obj_xy.shape[1]), -1, np.int64)
                dest = obj_of[frames]
                xy[dest] = _inside(obj_xy[src_obj] + shift, (height, width))
                sc[dest] = np.where(near, obj_score[src_obj], 0.0)
                cl[dest] = np.where(near, obj_cls[src_obj], -1)
                add_xy = np.concatenate([add_xy, xy], axis=1)
                add_score = np.concatenate([add_score, sc], axis=1)
                add_cls = np.concatenate([add_cls, cl], axis=1)
        clip = _with_rows(clip, rows_kp, rows_score, _new_ids(clip, len(rows_kp)))
        return _with_objects(clip, add_xy, add_score, add_cls)


class IdSwitch(Shift):
    """The tracker gives a person a new id, ``value`` times a minute."""

    name, default, bounds, low_open = 'id-switch', 6.0, (0.0, 600.0), True
    text = ('id-switch[:R]  the tracker gives each person a new track id R times a minute '
            '(default {default})')
    train_range = (20.0, 120.0)

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        kp, score = _persons(clip)
        times = frame_times(clip)
        rate = self.value / 60.0
        duration = max(times[-1] - times[0], 1e-3)
        rows_kp, rows_score, rows_id = [], [], []
        next_id = int(person_ids(clip).max()) + 1 if kp.shape[0] else 0
        for m, pid in enumerate(person_ids(clip).tolist()):
            cuts = np.sort(rng.uniform(times[0], times[-1], rng.poisson(rate * duration)))
            piece = np.searchsorted(cuts, times, side='right')           # [T] which id
            for p in range(len(cuts) + 1):
                on = piece == p
                if not (on[:, None] & (score[m] > 0)).any():
                    continue
                rows_kp.append(np.where(on[:, None, None], kp[m], 0.0))
                rows_score.append(np.where(on[:, None], score[m], 0.0))
                if p == 0:
                    rows_id.append(pid)
                else:
                    rows_id.append(next_id)
                    next_id += 1
        out = dict(clip)
        v = kp.shape[2]
        out['keypoint'] = np.asarray(rows_kp, np.float32).reshape(-1, len(times), v, 2)
        out['keypoint_score'] = np.asarray(rows_score, np.float32).reshape(-1, len(times), v)
        out['person_id'] = np.asarray(rows_id, np.int64)
        return out


class FrameRate(Shift):
    """The camera runs at ``value`` frames per second (frames dropped on that grid)."""

    name, default, bounds, low_open = 'fps', 15.0, (0.0, 1000.0), True
    text = 'fps[:F]  the camera and both detectors run at F frames per second (default {default})'
    train_range = (8.0, 20.0)

    @staticmethod
    def _keep(times: Any, fps: float) -> Any:
        if not len(times):
            return np.zeros(0, bool)
        slot = np.floor((times - times[0]) * fps + 1e-6)
        return np.concatenate([[True], slot[1:] != slot[:-1]])

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        keep = self._keep(frame_times(clip), self.value)
        out = dict(clip)
        for key in ('keypoint', 'keypoint_score'):
            out[key] = np.asarray(clip[key])[:, keep]
        for key in FRAME_KEYS:
            if key in clip:
                out[key] = np.asarray(clip[key])[keep]
        obj_keep = (self._keep(np.asarray(clip['object_stamp'], np.float64), self.value)
                    if 'object_stamp' in clip else keep)
        for key in ('object_xy', 'object_score', 'object_class') + OBJECT_FRAME_KEYS:
            if key in clip:
                out[key] = np.asarray(clip[key])[obj_keep]
        out['total_frames'] = int(keep.sum())
        return out


class Resolution(Shift):
    """The camera's image is ``W x H`` pixels (everything scaled to fit, centred)."""

    name = 'resolution'
    default = (1280, 720)  # type: ignore[assignment]  # a size, where other shifts have a number
    text = ('resolution[:WxH]  the camera image is W x H pixels: every point scaled to fit, '
            'centred (run the recognizer with image_width / image_height set to it; default '
            '1280x720)')
    train_range = (0.33, 1.0)

    @classmethod
    def parse(cls, text: str) -> Any:
        """Return the shift of ``WxH`` text."""
        parts = str(text).lower().split('x')
        try:
            width, height = (int(p) for p in parts)
        except ValueError:
            raise ValueError(f'resolution:{text}: expected WxH, e.g. 1280x720') from None
        return cls((width, height))

    @classmethod
    def check(cls, value: Any) -> Tuple[Any, Any]:
        """Return ``(W, H)`` if both are in [16, 100000]."""
        width, height = value
        if not (16 <= width <= 100000 and 16 <= height <= 100000):
            raise ValueError(f'resolution:{width}x{height}: width and height must be in '
                             f'[16, 100000]')
        return int(width), int(height)

    @classmethod
    def draw(cls, rng: Any) -> Tuple[Any, Any]:
        """Return a camera of the 1920x1080 one's aspect, scaled by the training range."""
        scale = rng.uniform(*cls.train_range)
        return int(round(1920 * scale)), int(round(1080 * scale))

    @property
    def spec(self) -> str:
        """Return ``resolution:WxH``."""
        return f'{self.name}:{self.value[0]}x{self.value[1]}'

    def params(self) -> Dict[str, Any]:
        """Return the image size the recognizer must be told."""
        return {'image_width': self.value[0], 'image_height': self.value[1]}

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        height, width = _shape(clip)
        new_w, new_h = self.value
        scale = min(new_w / width, new_h / height)
        offset = np.array([(new_w - scale * width) / 2, (new_h - scale * height) / 2])
        kp, score = _persons(clip)
        clip['keypoint'] = np.where((score > 0)[..., None], kp * scale + offset, 0.0).astype(
            np.float32)
        xy = np.asarray(clip['object_xy'], np.float32)
        clip['object_xy'] = np.where((np.asarray(clip['object_score']) > 0)[..., None],
                                     xy * scale + offset, 0.0).astype(np.float32)
        clip['img_shape'] = (new_h, new_w)
        return clip


class Noise(Shift):
    """White pose noise: each joint moves by a Gaussian of ``value`` x body size."""

    name, default, bounds = 'noise', 0.01, (0.0, 0.5)
    text = 'noise[:F]  white pose noise: each seen joint moves by a Gaussian of F x body size ' \
           '(default {default})'
    train_range = (0.0, 0.02)

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        kp, score = _persons(clip)
        sigma = (self.value * body_sizes(kp, score))[:, None, None, None]
        moved = _inside(kp + rng.normal(size=kp.shape) * sigma, _shape(clip))
        clip['keypoint'] = np.where((score > 0)[..., None], moved, 0.0).astype(np.float32)
        return clip


class Drift(Shift):
    """Slowly drifting pose error: each joint's offset wanders below 0.5 Hz."""

    name, default, bounds = 'drift', 0.02, (0.0, 0.5)
    text = ("drift[:F]  slowly drifting pose error: each joint's offset wanders (below 0.5 Hz) "
            'with an RMS of F x body size (default {default})')
    train_range = (0.0, 0.04)

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        kp, score = _persons(clip)
        m, t, v, _ = kp.shape
        rms = self.value * body_sizes(kp, score)
        wave = _slow_noise(rng, frame_times(clip), (m, v, 2), 1.0)         # [M, V, 2, T]
        offset = wave.transpose(0, 3, 1, 2) * rms[:, None, None, None]
        moved = _inside(kp + offset, _shape(clip))
        clip['keypoint'] = np.where((score > 0)[..., None], moved, 0.0).astype(np.float32)
        return clip


class MissJoints(Shift):
    """A fraction of the seen joints are missed (score 0 at (0, 0))."""

    name, default, bounds = 'miss-joints', 0.2, (0.0, 1.0)
    text = 'miss-joints[:P]  a fraction P of the seen joints are missed: score 0 at (0, 0) ' \
           '(default {default})'
    train_range = (0.0, 0.3)

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        kp, score = _persons(clip)
        miss = rng.random(score.shape) < self.value
        clip['keypoint_score'] = np.where(miss, 0.0, score).astype(np.float32)
        clip['keypoint'] = np.where(miss[..., None], 0.0, kp).astype(np.float32)
        return clip


class LowJoints(Shift):
    """An always-17 estimator: joints it did not see are published anywhere, with a low score."""

    name, default, bounds = 'low-joints', 0.1, (0.0, 1.0)
    text = ('low-joints[:P]  an always-17 estimator (MMPose, RTMPose, MediaPipe): every joint '
            'not seen, and a fraction P of the seen ones, is published at an arbitrary place in '
            f'the image with a score in [{LOW_SCORE_RANGE[0]:g}, {LOW_SCORE_RANGE[1]:g}] '
            '(default {default})')
    train_range = (0.0, 0.2)

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        kp, score = _persons(clip)
        height, width = _shape(clip)
        present = seen(score)[..., None]
        low = present & ((score <= 0) | (rng.random(score.shape) < self.value))
        where = rng.uniform(0.0, 1.0, kp.shape) * [width - 1.0, height - 1.0]
        clip['keypoint'] = np.where(low[..., None], where, kp).astype(np.float32)
        clip['keypoint_score'] = np.where(low, rng.uniform(*LOW_SCORE_RANGE, score.shape),
                                          score).astype(np.float32)
        return clip


class MissObjects(Shift):
    """A fraction of the object detections are missed."""

    name, default, bounds = 'miss-objects', 0.3, (0.0, 1.0)
    text = 'miss-objects[:P]  a fraction P of the object detections are missed (default ' \
           '{default})'
    train_range = (0.0, 0.5)

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        score = np.asarray(clip['object_score'], np.float32)
        miss = rng.random(score.shape) < self.value
        clip['object_score'] = np.where(miss, 0.0, score).astype(np.float32)
        clip['object_class'] = np.where(miss, -1, np.asarray(clip['object_class'])).astype(
            np.int64)
        return clip


class FalseObjects(Shift):
    """False object detections, ``value`` in a frame on average, each lasting 1-25 frames."""

    name, default, bounds = 'false-objects', 1.0, (0.0, 50.0)
    text = ('false-objects[:R]  false object detections, R per frame on average, each of a '
            'random class at a random place for 1-25 frames, score '
            f'{FALSE_OBJECT_SCORES[0]:g}-{FALSE_OBJECT_SCORES[1]:g} (default {{default}})')
    train_range = (0.0, 2.0)

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        height, width = _shape(clip)
        u = np.shape(clip['object_score'])[0]
        births = rng.poisson(self.value / 13.0, u)
        count = int(births.sum())
        if not count:
            return clip
        start = np.repeat(np.arange(u), births)
        life = rng.integers(1, 26, count)
        frames = np.arange(u)[:, None]
        on = (frames >= start) & (frames < start + life)                   # [U, E]
        xy = np.broadcast_to(rng.uniform(0.0, 1.0, (count, 2)) * [width - 1.0, height - 1.0],
                             (u, count, 2))
        score = np.where(on, rng.uniform(*FALSE_OBJECT_SCORES, count), 0.0)
        cls = np.broadcast_to(rng.integers(0, len(IKEA_OBJECT_CLASSES), count), (u, count))
        return _with_objects(clip, xy, score, cls)


class LateObjects(Shift):
    """The object detector's messages arrive ``value`` seconds after the skeletons of the frame."""

    name, default, bounds, low_open = 'late-objects', 0.2, (0.0, 10.0), True
    text = ('late-objects[:S]  object messages arrive S seconds after the skeletons of their '
            'frame (stamps unchanged; a window then ends before its objects are in; default '
            '{default})')
    train_range = (0.04, 0.4)

    def apply(self, clip: Dict[str, Any], rng: Any) -> Any:
        if 'stamp' in clip:  # a stream: delay the messages (perturb writes them later)
            clip['object_delay_s'] = float(clip.get('object_delay_s', 0.0)) + self.value
            return clip
        # a window: its newest frames were cut before their objects came
        late = frame_times(clip) > frame_times(clip)[-1] - self.value
        score = np.asarray(clip['object_score'], np.float32)
        clip['object_score'] = np.where(late[:, None], 0.0, score).astype(np.float32)
        clip['object_class'] = np.where(late[:, None], -1, np.asarray(clip['object_class']))
        return clip


#: Every shift by name, in the order training applies them (persons, tracks, timing, camera,
#: pose, objects).
SHIFTS = {cls.name: cls for cls in (Bystander, PasserBy, CoWorker, IdSwitch, FrameRate,
                                    Resolution, Noise, Drift, MissJoints, LowJoints, MissObjects,
                                    FalseObjects, LateObjects)}


def parse_shift(spec: Any) -> Any:
    """Return the :class:`Shift` of ``NAME[:VALUE]``; ValueError (one line) on a bad spec."""
    name, sep, value = str(spec).strip().partition(':')
    if name not in SHIFTS:
        raise ValueError(f'shift {name!r}: must be one of {", ".join(SHIFTS)}')
    cls = SHIFTS[name]
    if not sep:
        return cls()
    return cls.parse(value)


def help_lines() -> List[Any]:
    """Return one help line per shift."""
    return [cls.describe() for cls in SHIFTS.values()]


class RandomShifts:
    """
    Training: each shift drawn with probability ``probability``, at a random strength.

    The shifts run in :data:`SHIFTS` order, each at a strength from its
    ``train_range``, all drawing from ``rng``; ``probability`` 0 is a no-op
    (the clip is returned unchanged). ``names`` limits the shifts drawn.
    """

    def __init__(self, probability: float = 0.1, rng: Any = None,
                 names: Optional[Sequence[str]] = None) -> None:
        if not 0.0 <= float(probability) <= 1.0:
            raise ValueError(f'shift probability must be in [0, 1], got {probability!r}')
        unknown = sorted(set(names or ()) - set(SHIFTS))
        if unknown:
            raise ValueError(f'shift {unknown[0]!r}: must be one of {", ".join(SHIFTS)}')
        self.probability = float(probability)
        self.rng = np.random.default_rng(rng)
        self.names = tuple(names or SHIFTS)

    def __call__(self, clip: Dict[str, Any]) -> Any:
        if not self.probability:
            return clip
        for name in SHIFTS:
            if name in self.names and self.rng.random() < self.probability:
                cls = SHIFTS[name]
                clip = cls(cls.draw(self.rng))(clip, self.rng)
        return clip
