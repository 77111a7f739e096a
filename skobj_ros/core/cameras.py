"""
Several cameras in one recognizer: one window per camera per tick, one batched forward pass.

A cell often has two or three cameras looking at the same work (IKEA ASM
records three views). Each camera keeps its own
:class:`skobj_ros.core.recognizer.Recognizer` (synchronizer, sliding
window, encoder) so its results are exactly what a single-camera
recognizer would give it; the cameras share one model and backend, and the
windows due at the same tick go through the network together
(:func:`run_batch`), which keeps the small late layers' work per core
larger. :class:`Fusion` then combines the cameras' latest results: the mean
of their class probabilities over the windows that end within one stride
of the newest, saying which cameras took part. No ROS here, so the node,
the tests and the bench share it.
"""

import re
import time
from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np

#: Version of the ``action_result_fused`` JSON schema (see README, "Several cameras").
FUSED_SCHEMA = 'skobj_ros/action_result_fused/1'

_NAMESPACE = re.compile(r'^/?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$')


def check_cameras(cameras: Sequence[str]) -> Any:
    """
    Return the camera namespaces as a tuple; raise ValueError naming a bad one.

    Each entry is a ROS namespace (``cam_top``, ``cell1/front``, or absolute
    ``/cam_top``); the empty list is one unnamed camera (the topics of a
    single-camera node). Duplicates are refused: two entries would read the
    same topics.
    """
    cameras = tuple(str(c).strip() for c in (cameras or ()))
    for cam in cameras:
        if not _NAMESPACE.match(cam):
            raise ValueError(f'cameras: {cam!r} is not a ROS namespace (letters, digits, '
                             "'_', segments separated by '/', each starting with a letter)")
    names = [c.strip('/') for c in cameras]
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise ValueError(f'cameras: {dup} listed more than once')
    return cameras


def run_batch(items: Any, backend: Any, keep_input: bool = False) -> Any:
    """
    Encode and classify the windows ``items`` [(recognizer, snapshot)] in one forward pass.

    Returns one result dict per item (``Recognizer.make_result``), in order.
    Every recognizer must share ``backend`` (one model, one window shape).
    A result's ``encode_ms`` is its own window's; ``inference_ms`` is the
    whole batch's forward pass. With ``keep_input`` return ``(results,
    imgs)``: the network inputs too (the debug picture).
    """
    if not items:
        return ([], []) if keep_input else []
    if len(items) == 1:  # one window: exactly what its recognizer computes alone
        got = items[0][0].run(items[0][1], keep_input=keep_input)
        return ([got[0]], [got[1]]) if keep_input else [got]
    imgs, encode_ms = [], []
    for recognizer, snap in items:
        t0 = time.perf_counter()
        imgs.append(recognizer.pipeline(dict(snap.clip))['imgs'])
        encode_ms.append(1e3 * (time.perf_counter() - t0))
    t1 = time.perf_counter()
    probs = list(backend.probs_batch(np.stack(imgs)))
    inference_ms = 1e3 * (time.perf_counter() - t1)
    results = []
    for (recognizer, snap), p, enc in zip(items, probs, encode_ms):
        results.append(recognizer.make_result(snap, p, encode_ms=enc, inference_ms=inference_ms))
    return (results, imgs) if keep_input else results


class Fusion:
    """
    Late fusion of the cameras' results: mean probabilities over the windows of one stride.

    :meth:`add` takes each camera's newest result; :meth:`fuse` averages
    the probabilities of every camera whose newest window ends within
    ``stride_sec`` of the newest window of all (a camera that stopped
    sending drops out by itself), and says which cameras took part.
    """

    def __init__(self, class_names: Sequence[str], stride_sec: float) -> None:
        self.class_names = list(class_names)
        self.stride_sec = float(stride_sec)
        self._latest: Dict[str, Any] = {}

    def add(self, camera: str, result: Any) -> None:
        """Remember ``camera``'s newest result (an ``action_result`` dict)."""
        self._latest[camera] = result

    def fuse(self) -> Optional[Dict[str, Any]]:
        """Return the fused result dict (schema FUSED_SCHEMA), or None before any result."""
        if not self._latest:
            return None
        newest = max(r['stamp'] for r in self._latest.values())
        taking = {cam: r for cam, r in sorted(self._latest.items())
                  if r['stamp'] >= newest - self.stride_sec - 1e-9}
        probs = np.mean([[r['scores'][name] for name in self.class_names]
                         for r in taking.values()], axis=0)
        best = int(np.argmax(probs))
        first = next(iter(taking.values()))
        return {
            'schema': FUSED_SCHEMA,
            'stamp': float(newest),
            'window_start': float(min(r['window_start'] for r in taking.values())),
            'label': self.class_names[best],
            'label_index': best,
            'score': float(probs[best]),
            'scores': {name: float(p) for name, p in zip(self.class_names, probs)},
            'fusion': 'mean',
            'cameras': list(taking),
            'camera_labels': {cam: r['label'] for cam, r in taking.items()},
            'camera_stamps': {cam: r['stamp'] for cam, r in taking.items()},
            'left_out': sorted(set(self._latest) - set(taking)),
            'model': first['model'],
        }


class CameraSet:
    """
    The recognizers of every camera of one node, sharing one model and backend.

    ``cameras`` empty is today's single stream (one recognizer, the name
    ``''``, plain topics). Every camera gets its own
    :class:`~skobj_ros.core.recognizer.Recognizer` (window, synchronizer,
    encoder) built from ``first``'s backend, model meta and settings, so
    a camera's results are what a single-camera node would publish for it.
    """

    def __init__(self, first: Any, cameras: Sequence[str] = ()) -> None:
        from skobj_ros.core.recognizer import Recognizer, RecognizerConfig
        self.names = check_cameras(cameras) or ('',)
        self.cores = {self.names[0]: first}
        for name in self.names[1:]:
            self.cores[name] = Recognizer(first.backend, first.meta, first.checkpoint_id,
                                          RecognizerConfig(**vars(first.config)),
                                          task=first.smoother.task)
        self.fusion = Fusion(first.meta.class_names, first.config.stride_sec)
        #: {camera: reason} of the cameras the last :meth:`snapshot` found no window for.
        self.last_skipped: Dict[str, int] = {}

    @property
    def config(self) -> Any:
        """Return the settings every camera shares (the first camera's)."""
        return self.first.config

    def snapshot(self, now: Optional[float] = None) -> Tuple[Any, Any]:
        """
        Return ``(ready, None)``, or ``(None, reason)`` when no camera has a window.

        The :class:`~skobj_ros.core.scheduler.Scheduler`'s view of the
        cameras as one recognizer: ``ready`` is :meth:`snapshots`' list, the
        reason the first camera's; :attr:`last_skipped` names the cameras
        without a window either way.
        """
        ready, self.last_skipped = self.snapshots(now)
        if ready:
            return ready, None
        return None, self.last_skipped[self.names[0]]

    @property
    def multi(self) -> bool:
        """Return whether there are named cameras (fused outputs, per-camera topics)."""
        return self.names != ('',)

    @property
    def first(self) -> Any:
        """Return the first camera's recognizer (settings, meta and backend of all)."""
        return self.cores[self.names[0]]

    def reconfigure(self, **changes: Any) -> None:
        """Apply runtime setting changes to every camera; raise ValueError and keep the old."""
        self.first.reconfigure(**changes)  # raises (keeping the old settings) if bad
        for core in self.cores.values():
            if core is not self.first:
                core.reconfigure(**changes)
        self.fusion.stride_sec = self.first.config.stride_sec

    def snapshots(self, now: Optional[float] = None) -> Tuple[Any, Any]:
        """Return ``([(camera, snapshot)], {camera: skip reason})`` for one tick."""
        ready, skipped = [], {}
        for name, core in self.cores.items():
            snap, why = core.snapshot(now)
            if snap is None:
                skipped[name] = why
            else:
                ready.append((name, snap))
        return ready, skipped

    def run_tick(self, snap: Any, keep_input: bool = False,
                 clock: Any = time.monotonic) -> Tuple[Any, ...]:
        """
        Classify one tick's windows; return ``(out, fused, imgs, run_ms, latency_ms)``.

        ``snap`` is one camera's Snapshot or a tick's ``[(camera, snapshot)]``
        (see :meth:`run`).  Each result's ``latency_ms`` is the time from its
        newest frame's arrival to now on ``clock`` (the clock arrivals are
        stamped with), the fused result's and ``latency_ms`` the largest;
        ``run_ms`` is the time the batch took (encode + classify).
        """
        ready = snap if isinstance(snap, list) else [(self.names[0], snap)]
        t0 = time.perf_counter()
        out, fused, imgs = self.run(ready, keep_input=keep_input)
        run_ms = 1e3 * (time.perf_counter() - t0)
        latency = 0.0
        for (_, result), (_, one) in zip(out, ready):
            result['latency_ms'] = round(1e3 * (clock() - one.newest_received), 3)
            latency = max(latency, result['latency_ms'])
        if fused is not None:
            fused['latency_ms'] = latency
        return out, fused, imgs, run_ms, latency

    def describe(self) -> Any:
        """Return the one start-up line: model, backend, window, cameras, classes, training."""
        from skobj_ros.networks.provenance import training_summary
        core = self.first
        meta, config = core.meta, core.config
        return (f'model {core.checkpoint_id} ({meta.modality}, {len(meta.class_names)} classes, '
                f'{meta.model_type} {meta.input_text}, '
                f'objects {core.object_mode}, persons {core.person_selection}), backend '
                f'{core.backend.describe()}, '
                f'window {config.window_sec} s every {config.stride_sec} s'
                + (f', cameras {list(self.names)} (one batch per tick, fused on action_fused)'
                   if self.multi else '')
                + f'; classes {list(meta.class_names)}; {training_summary(meta)}')

    def run(self, ready: Any, keep_input: bool = False) -> Tuple[Any, Any, Any]:
        """
        Classify the windows ``ready`` [(camera, snapshot)] in one batch.

        Returns ``([(camera, result)], fused, imgs)``; ``fused`` is the late fusion
        over the cameras' newest results (None with a single unnamed camera,
        whose results are exactly a single-camera recognizer's). Named
        cameras' results also carry ``camera`` and ``batch`` (windows in the
        forward pass). ``imgs`` is the first window's network input with
        ``keep_input`` (the debug picture), else None.
        """
        results, imgs = run_batch([(self.cores[name], snap) for name, snap in ready],
                                  self.first.backend, keep_input=True)
        out = list(zip([name for name, _ in ready], results))
        first = imgs[0] if keep_input and imgs else None
        if not self.multi:
            return out, None, first
        for name, result in out:
            result['camera'] = name
            result['batch'] = len(out)
            self.fusion.add(name, result)
        return out, self.fusion.fuse(), first


def build_cameras(params: Any, no_model: Any, call: Any = None) -> Tuple[Any, Any]:
    """
    Return ``(cameras, warmup_ms)``: the :class:`CameraSet` the node's parameters describe.

    ``call(fn)`` runs the model work where torch must run (the node's
    inference thread; default: here).  Every failure is a ValueError of one
    line; a checkpoint expectation the model contradicts names the
    parameter that set it.  With ``warmup`` one inference runs first and
    ``warmup_ms`` is its time, else None.
    """
    from skobj_ros.core.recognizer import build_recognizer, EXPECT_PARAMS
    call = call or (lambda fn: fn())
    try:
        core = call(lambda: build_recognizer(params, no_model=no_model))
    except ValueError as exc:  # CheckpointError is a ValueError
        field = getattr(exc, 'field', None)  # the checkpoint field an expectation contradicts
        hint = f' by parameter {EXPECT_PARAMS[field]}' if field in EXPECT_PARAMS else ''
        raise ValueError(f'{exc}{hint}') from None
    warmup_ms = None
    if params['warmup']:
        t0 = time.perf_counter()
        try:
            call(core.warmup)
        except Exception as exc:  # noqa: BLE001 - one line for the user, not a traceback
            raise ValueError(f'warm-up inference failed: {exc!r}') from None
        warmup_ms = 1e3 * (time.perf_counter() - t0)
    return CameraSet(core, params['cameras']), warmup_ms
