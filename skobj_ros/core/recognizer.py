"""
The recognition core: messages in, one result per window out, no ROS.

The node, offline bag inference and the benchmarks all drive this one
class, so they cannot disagree about synchronization, windowing, encoding
or the model. Work is split in two so a node can hold its lock only for the
cheap part: :meth:`Recognizer.snapshot` copies the window into a clip dict
(microseconds), :meth:`Recognizer.run` encodes and classifies it (the
expensive part, safe to run while new messages keep arriving).
"""

from dataclasses import dataclass
import time
from typing import Any, Dict, Optional, Tuple

import numpy as np

from skobj_ros.core.anticipation import anticipate, Pace
from skobj_ros.core.params import default, validate
from skobj_ros.core.persons import resolve_selection
from skobj_ros.core.smoothing import check_settings, LabelSmoother, settings_of
from skobj_ros.core.sync import Synchronizer
from skobj_ros.core.window import frames_to_clip, SlidingWindow, window_start
from skobj_ros.encoding import pipeline_for

#: Version of the ``action_result`` JSON schema (see README, "Topic contract").
RESULT_SCHEMA = 'skobj_ros/action_result/2'

#: Extra history the window keeps beyond ``window_sec`` so frames that arrive ahead
#: of a (sim-time) clock tick do not push the tick's own window out of the buffer.
LOOKAHEAD_SEC = 0.5


@dataclass
class RecognizerConfig:
    """
    Online settings; the model's own settings come from its checkpoint.

    Defaults and ranges are the parameter table's (:mod:`skobj_ros.core.params`);
    a field here is a parameter the core itself reads.
    """

    window_sec: float = default('window_sec')
    stride_sec: float = default('stride_sec')
    min_frames: int = default('min_frames')
    min_window_fill: float = default('min_window_fill')  # fraction of window_sec the frames span
    sync_slop: float = default('sync_slop')
    object_mode: str = default('object_mode')  # '' = the checkpoint's mode
    object_score_threshold: float = default('object_score_threshold')
    keypoint_score_threshold: float = default('keypoint_score_threshold')  # joints below: missing
    image_width: int = default('image_width')
    image_height: int = default('image_height')
    max_persons: int = default('max_persons')
    person_selection: str = default('person_selection')  # 'auto' = the checkpoint's
    smoothing_windows: int = default('smoothing_windows')  # 1 = raw labels
    smoothing_mode: str = default('smoothing_mode')  # mean | agree | task (core/smoothing.py)
    switch_score: float = default('switch_score')  # agree: switch at once from here; 1 = off
    evidence_weight: float = default('evidence_weight')  # task: exponent on window probabilities
    switch_ratio: float = default('switch_ratio')  # task: hysteresis on the belief; 1 = off
    switch_margin: float = default('switch_margin')  # task: and over every other class; 1 = off
    min_score: float = default('min_score')  # 0 = no threshold
    unknown_label: str = default('unknown_label')

    def validate(self) -> None:
        """Raise ValueError naming the first setting out of range (the table's ranges)."""
        validate(vars(self))
        why = check_settings(**settings_of(self))
        if why:
            raise ValueError(why)


@dataclass
class Snapshot:
    """A window copied out of the recognizer, ready to be encoded and classified."""

    clip: dict
    stamp: float
    window_start: float
    frames: int
    persons: int
    object_frames: int
    newest_received: float
    person_track: Optional[int] = None     # the worker's track id (person_selection worker)
    person_tracks: tuple = ()    # every track id encoded


class Recognizer:
    """Synchronizer + sliding window + encoder + model for one camera stream."""

    def __init__(self, backend: Any, meta: Any, checkpoint_id: str, config: Any = None,
                 task: Any = None) -> None:
        self.config = config or RecognizerConfig()
        self.config.validate()
        self.backend = backend
        self.meta = meta
        self.checkpoint_id = checkpoint_id
        self.window = SlidingWindow(self.config.window_sec + LOOKAHEAD_SEC)
        self.sync = Synchronizer(self.config.sync_slop,
                                 buffer_sec=max(10.0, 2 * self.config.window_sec))
        self._last_end = float('-inf')  # stamp of the newest frame already classified
        self._worker = None  # the track id the last window held as the worker
        self._worker_since = None  # stamp of the first window that held it
        self.smoother = LabelSmoother(meta.class_names, task=task, **settings_of(self.config))
        self._pace = Pace()  # the worker's pace on this stream, for next_in_s
        self._build_pipeline()

    # -- configuration -------------------------------------------------------------------------
    @property
    def object_mode(self) -> Optional[str]:
        """Return the object mode in force: the override, else the checkpoint's."""
        return self.config.object_mode or self.meta.object_mode

    @property
    def person_selection(self) -> Any:
        """Return the person selection in force: the setting, ``auto`` = the checkpoint's."""
        return resolve_selection(self.config.person_selection, self.meta)

    def _build_pipeline(self) -> None:
        self.pipeline = self._pipeline_for(self.config)

    def _pipeline_for(self, config: Any) -> Any:
        """Return the checkpoint's encoder under ``config``; ValueError if it cannot be built."""
        return pipeline_for(self.meta, object_mode=config.object_mode or self.meta.object_mode,
                            object_score_threshold=config.object_score_threshold,
                            keypoint_score_threshold=config.keypoint_score_threshold)

    def reconfigure(self, **changes: Any) -> None:
        """Apply runtime changes atomically; raise ValueError and keep the old ones if bad."""
        fields = dict(vars(self.config))
        unknown = set(changes) - set(fields)
        if unknown:
            raise ValueError(f'unknown setting(s): {sorted(unknown)}')
        fields.update(changes)
        candidate = RecognizerConfig(**fields)
        candidate.validate()
        pipeline = self._pipeline_for(candidate)
        self.config = candidate
        self.window.window_sec = candidate.window_sec + LOOKAHEAD_SEC
        self.sync.slop = candidate.sync_slop
        self.smoother.configure(**settings_of(candidate))
        self.pipeline = pipeline

    # -- input -----------------------------------------------------------------------------------
    def add_skeletons(self, skeletons: Any) -> Any:
        """Push one parsed skeleton frame; return a reset reason string or None."""
        reason = self.window.push(skeletons)
        if reason:
            self.smoother.reset()  # a window reset starts a new stream for the labels too
            self._worker = self._worker_since = None
        if reason == 'backwards':
            self._last_end = float('-inf')
            newest = self.sync.newest_stamp
            if newest is not None and newest > skeletons.stamp + self.sync.reset_backwards_sec:
                # Objects still on the old timeline can never pair with frames of the new one
                # (if objects jumped back first, their buffer already restarted).
                self.sync.clear()
        return reason

    def add_objects(self, objects: Any) -> Any:
        """Buffer one parsed object message; return True if it reset the buffer."""
        return self.sync.add_objects(objects)

    # -- inference -------------------------------------------------------------------------------
    def warmup(self) -> Any:
        """Run one window of a still person through the pipeline so the first real one is fast."""
        # PC3D samples clip_len frames; the 2D-CNN takes the window's frames (at 25 fps).
        t = self.meta.clip_len or max(self.config.min_frames, int(round(self.config.window_sec
                                                                        * 25)))
        v = len(self.meta.joint_names)
        rng = np.random.default_rng(0)
        kp = rng.uniform(400, 800, (1, 1, v, 2)).astype(np.float32).repeat(t, axis=1)
        clip = {'keypoint': kp, 'keypoint_score': np.ones((1, t, v), np.float32),
                'object_xy': np.full((t, 1, 2), 600, np.float32),
                'object_score': np.ones((t, 1), np.float32),
                'object_class': np.zeros((t, 1), np.int64),
                'img_shape': (self.config.image_height, self.config.image_width),
                'total_frames': t}
        return self.backend(self.pipeline(clip)['imgs'])

    def snapshot(self, now: Optional[float] = None) -> Tuple[Any, Any]:
        """
        Copy the current window out, or return (None, reason) when it must be skipped.

        With ``now`` (the clock time of the tick, given under sim time), frames
        stamped after it wait for a later tick, so the window a tick sees does
        not depend on how far message delivery ran ahead of the clock: online
        replay and offline bag inference then cut identical windows.
        """
        frames = self.window.frames()
        if now is not None:
            frames = [f for f in frames if f.stamp <= now + 1e-9]
        if not frames or frames[-1].stamp <= self._last_end:
            return None, 'no_fresh_skeletons'
        end = frames[-1].stamp
        frames = frames[window_start([f.stamp for f in frames], end, self.config.window_sec):]
        if len(frames) < self.config.min_frames:
            return None, 'too_few_frames'
        capped = len(self.window) >= self.window.max_frames  # dense stamps: as full as it gets
        if not capped and (end - frames[0].stamp
                           < self.config.min_window_fill * self.config.window_sec - 1e-6):
            # the network was trained on full windows: a stream's first fraction of one
            # is guessed at, and the guess would be published and smoothed in
            return None, 'window_filling'
        self._last_end = end
        paired = self.sync.pair(frames, until=now)
        clip = frames_to_clip(
            paired, num_joints=len(self.meta.joint_names),
            img_shape=(self.config.image_height, self.config.image_width),
            max_persons=self.config.max_persons, person_selection=self.person_selection,
            score_floor=self.config.keypoint_score_threshold,
            object_threshold=self.config.object_score_threshold, prefer=self._worker,
            held_sec=0.0 if self._worker_since is None else end - self._worker_since)
        if clip['person_track'] is not None and clip['person_track'] != self._worker:
            self._worker, self._worker_since = clip['person_track'], end
        snap = Snapshot(
            clip=clip,
            stamp=float(end),
            window_start=float(frames[0].stamp),
            frames=len(frames),
            persons=int(clip['keypoint'].shape[0]),
            object_frames=sum(1 for f in paired if f.objects is not None),
            newest_received=max(f.received for f in frames),
            person_track=clip['person_track'],
            person_tracks=tuple(clip['person_tracks']),
        )
        return snap, None

    def run(self, snap: Any, keep_input: bool = False) -> Any:
        """
        Encode and classify a snapshot; return the result dict (latency filled by caller).

        With ``keep_input`` return ``(result, imgs)``: the network input
        ``[C, T, H, W]`` too, for the debug picture (no copy is made).
        """
        t0 = time.perf_counter()
        imgs = self.pipeline(dict(snap.clip))['imgs']
        t1 = time.perf_counter()
        probs = np.asarray(self.backend(imgs), dtype=np.float64)
        t2 = time.perf_counter()
        result = self.make_result(snap, probs, encode_ms=(t1 - t0) * 1e3,
                                  inference_ms=(t2 - t1) * 1e3)
        return (result, imgs) if keep_input else result

    def make_result(self, snap: Any, probs: np.ndarray, encode_ms: float = 0.0,
                    inference_ms: float = 0.0) -> Dict[str, Any]:
        """
        Build the ``action_result`` dict (schema RESULT_SCHEMA) from class probabilities.

        ``label``/``score``/``scores`` are this window's own; ``smoothed_*`` is the
        decision over the last ``smoothing_windows`` windows (what ``action``
        publishes) and ``action_started`` the stamp at which that decision's action is
        estimated to have begun (:mod:`skobj_ros.core.smoothing`); ``next_actions``,
        ``next_in_s``, ``next_source`` and ``pace`` what comes after it and when
        (:mod:`skobj_ros.core.anticipation`). Call it once per window, in window
        order: it advances the smoother.
        """
        names = self.meta.class_names
        best = int(np.argmax(probs))
        smoothed = self.smoother.update(probs, snap.stamp)
        task = self.smoother.task
        pace = self._pace.update(task, smoothed)
        upcoming = anticipate(task, smoothed.belief, smoothed.label_index,
                              snap.stamp - smoothed.started, pace=pace)
        return {
            'schema': RESULT_SCHEMA,
            'stamp': snap.stamp,
            'window_start': snap.window_start,
            'label': names[best],
            'label_index': best,
            'score': float(probs[best]),
            'scores': {name: float(p) for name, p in zip(names, probs)},
            'smoothed_label': smoothed.label,
            'smoothed_score': smoothed.score,
            'smoothing_windows': smoothed.windows,
            'action_started': smoothed.started,
            **upcoming.as_result(),
            'frames': snap.frames,
            'persons': snap.persons,
            'object_frames': snap.object_frames,
            'object_mode': self.object_mode,
            'person_selection': self.person_selection,
            'person_track': snap.person_track,
            'person_tracks': list(snap.person_tracks),
            'modality': self.meta.modality,
            'model_type': self.meta.model_type,
            'encode_ms': round(encode_ms, 3),
            'inference_ms': round(inference_ms, 3),
            'latency_ms': None,
            'model': self.checkpoint_id,
        }


NO_MODEL = 'no model: model_path is empty and this install has no bundled default model'

#: The node's NO_MODEL, with the two ways out.
NO_MODEL_HELP = (
    f'{NO_MODEL}. '
    'Train one with `python -m skobj_ros train ...`, or for a bring-up with random weights run '
    '`python -m skobj_ros make-checkpoint /tmp/random.safetensors` and pass '
    '`-p model_path:=/tmp/random.safetensors`.')


#: Checkpoint fields checked at build time -> the parameters that set the expectation.
EXPECT_PARAMS = {'class_names': 'expected_classes', 'object_classes': 'expected_object_classes'}


def build_recognizer(params: Any, no_model: Any = NO_MODEL) -> Any:
    """
    Return the Recognizer described by the node's parameter values ``params``.

    The node, ``infer-bag`` and the benchmark all build through here, so the
    same parameters always mean the same model, checks and backend. Raises
    ValueError (or CheckpointError, a ValueError) with a one-line reason.
    """
    from dataclasses import fields
    from skobj_ros.backends import set_threads
    from skobj_ros.core.task_model import for_checkpoint
    from skobj_ros.networks.checkpoint import load_checkpoint
    from skobj_ros.paths import default_model_path
    config = RecognizerConfig(**{f.name: params[f.name] for f in fields(RecognizerConfig)})
    config.validate()
    model_path = params['model_path'] or default_model_path()
    if not model_path:
        raise ValueError(no_model)
    expect = {key: tuple(params.get(name) or ()) or None for key, name in EXPECT_PARAMS.items()}
    model, meta, checkpoint_id = load_checkpoint(str(model_path), expect=expect)
    task, _ = for_checkpoint(params.get('task_model_path', ''), model_path, meta.class_names)
    set_threads(params['num_threads'])
    return Recognizer(_backend(params, model, meta, model_path, checkpoint_id), meta,
                      checkpoint_id, config, task=task)


def _backend(params: Any, model: Any, meta: Any, model_path: Any, checkpoint_id: str) -> Any:
    """
    Build the backend the parameters ask for.

    ``auto`` times its candidates on a real encoded window (a canned worker
    clip, :mod:`skobj_ros.encoding.example`) and, with ``allow_int8``, includes the
    checkpoint's int8 model if one beside it is usable; ``int8`` asks for
    that model whatever its agreement.
    """
    from skobj_ros.backends import make_backend
    kind = params['backend']
    int8, why = None, None
    if kind == 'int8' or (kind == 'auto' and params.get('allow_int8', True)):
        from skobj_ros.backends.quantize import find_int8, MIN_AGREEMENT
        int8, why = find_int8(model_path, checkpoint_id,
                              MIN_AGREEMENT if kind == 'auto' else 0.0)
    window = None
    if kind == 'auto':
        from skobj_ros.backends.timing import peers_enabled
        if peers_enabled():
            from skobj_ros.encoding.example import example_window
            window = example_window(meta)
    backend = make_backend(kind, model, window=window, int8_model=int8,
                           cadence_s=float(params['stride_sec']))
    if why and kind == 'auto' and window is not None:
        backend.notes.append(f'int8: {why}')  # type: ignore[union-attr]  # auto's notes
    return backend
