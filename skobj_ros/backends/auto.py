"""
Pick and build a backend by name: ``make_backend``, the one engine loop and the ``auto`` chain.

Which engines a network gets, in which order, and its eager reference are
its family's (:mod:`skobj_ros.families`); this module only walks them, the
same way for every family.
"""

import os
from pathlib import Path
import threading
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import ArrayLike
from skobj_ros import families
from skobj_ros.backends.base import Backend, BackendUnavailable, PRECISION_DTYPE
from skobj_ros.backends.cpu import cpu_features
from skobj_ros.backends.peers import make_peer_backend
from skobj_ros.backends.timing import peers_enabled, pick_fastest
from skobj_ros.errors import one_line
from torch import nn

#: A candidate of the chain: its label and how to build it.
Builder = Tuple[str, Callable[[], Backend]]

BACKENDS = ('auto', 'eager', 'fp32', 'bf16', 'onnxruntime', 'openvino', 'int8')
#: Backends run by a peer runtime on the exported network (:mod:`skobj_ros.backends.peers`).
PEER_KINDS = ('onnxruntime', 'openvino', 'int8')

#: Ways to run the fp32 / bf16 backends; a family offers some of them
#: (``Family.engines``); ``None`` picks the first of the family's that builds.
ENGINES = ('onednn', 'channels_last', 'compile')

#: Environment override of the engine (benchmarks, debugging).
ENGINE_ENV = 'SKOBJ_ROS_ENGINE'


class AutoBackend:
    """
    The first of a chain of backends that builds and runs its first window.

    Built lazily (without ``input_shape``), a backend meets its window shape
    only at the first call, so a failure there moves on to the next
    candidate instead of failing the node; after one good window errors
    propagate as usual.
    """

    def __init__(self, builders: Iterable[Builder],
                 input_shape: Optional[Sequence[int]] = None) -> None:
        self._builders = list(builders)
        self._lock = threading.Lock()
        self._proven = False
        self.notes: List[str] = []
        self.current: Backend = self._next()
        #: The timing line of :func:`~skobj_ros.backends.timing.pick_fastest` (None: not timed).
        self.timing: Optional[str] = None
        self.timings: Dict[str, float] = {}
        if input_shape is not None:
            self.warmup(input_shape)

    def _next(self) -> Backend:
        """Build and return the next candidate that builds (the caller makes it ``current``)."""
        while self._builders:
            kind, build = self._builders.pop(0)
            try:
                return build()
            except Exception as exc:  # noqa: BLE001 - fall back to the next candidate
                self.notes.append(f'{kind}: {one_line(exc)}')
        raise BackendUnavailable('no backend works here: ' + '; '.join(self.notes))

    def put_first(self, backend: Backend) -> None:
        """Run ``backend`` from now on; the current one becomes the first fallback."""
        with self._lock:
            previous = self.current
            self._builders.insert(0, (f'{previous.name}/{previous.engine}', lambda: previous))
            self.current = backend
            self._proven = False

    @property
    def name(self) -> str:
        """Name of the backend in use (``bf16``, ``fp32`` or ``eager``)."""
        return self.current.name

    @property
    def engine(self) -> str:
        """Engine of the backend in use."""
        return self.current.engine

    @property
    def tolerance(self) -> float:
        """Tolerance of the backend in use against eager."""
        return self.current.tolerance

    @property
    def startup_s(self) -> float:
        """Start-up seconds of the backend in use."""
        return self.current.startup_s

    def _first(self, run: Callable[[Backend], Any]) -> Any:
        with self._lock:
            while True:
                try:
                    result = run(self.current)
                    self._proven = True
                    return result
                except ValueError:
                    raise  # the caller's window is wrong, not the backend
                except Exception as exc:  # noqa: BLE001 - fall back to the next candidate
                    self.notes.append(f'{self.current.name}/{self.current.engine}: '
                                      f'{one_line(exc)}')
                    self.current = self._next()

    def __call__(self, imgs: ArrayLike) -> np.ndarray:
        """Classify one window with the current backend, falling back on a first failure."""
        if self._proven:
            return self.current(imgs)

        def run(backend: Backend) -> np.ndarray:
            probs = backend(imgs)
            if not np.all(np.isfinite(probs)):
                raise RuntimeError('non-finite output')
            return probs
        return self._first(run)

    def warmup(self, shape: Sequence[int]) -> float:
        """Prepare and run one window of ``shape``; return its seconds."""
        return self._first(lambda backend: backend.warmup(shape))

    def logits(self, imgs: ArrayLike) -> np.ndarray:
        """Return the chosen backend's logits for one window, float64 numpy."""
        if not self._proven:
            self(imgs)
        return self.current.logits(imgs)

    def logits_batch(self, imgs: ArrayLike) -> np.ndarray:
        """Return the chosen backend's logits for N windows ``[N, C, T, H, W]``."""
        if not self._proven:
            self(np.asarray(imgs)[0])
        return self.current.logits_batch(imgs)

    def probs_batch(self, imgs: ArrayLike) -> np.ndarray:
        """Classify N windows at once with the chosen backend; return ``[N, K]`` probabilities."""
        if not self._proven:
            self(np.asarray(imgs)[0])
        return self.current.probs_batch(imgs)

    def describe(self) -> str:
        """Return a one-line summary for logs, with the fallbacks taken."""
        text = f'auto -> {self.current.describe()}'
        if self.timing:
            text += f'; {self.timing}'
        return text + (f'; passed over: {"; ".join(self.notes)}' if self.notes else '')


def make_backend(kind: str, model: nn.Module, input_shape: Optional[Sequence[int]] = None,
                 engine: Optional[str] = None, window: Optional[ArrayLike] = None,
                 int8_model: Optional[Union[str, Path]] = None,
                 cadence_s: float = 0.0) -> Union[Backend, 'AutoBackend']:
    """
    Return the backend called ``kind``; ``auto`` picks the fastest that works here.

    ``input_shape`` (one window, e.g. ``meta.input_shape``) prepares and
    runs one window now, so start-up cost is paid here and reported in
    ``backend.startup_s``; without it the first call pays it (the node's
    warm-up window). ``engine`` (or the ``SKOBJ_ROS_ENGINE`` environment
    variable) forces one of the model family's engines for fp32 / bf16.
    Every backend has ``name`` (``eager``, ``fp32`` or ``bf16``: what
    ``auto`` chose), ``engine`` and ``describe()``.  A backend that cannot
    run here (no such engine for this family, no native bf16, no engine
    builds) raises :class:`BackendUnavailable`.

    ``onnxruntime``, ``openvino`` and ``int8`` run the exported network in a
    peer runtime (``int8``: OpenVINO on ``int8_model``, a file made by
    ``quantize``). ``auto`` given a real encoded ``window`` times its own
    backend against the peers and keeps the fastest at the node's cadence
    (``cadence_s``: its stride; :mod:`skobj_ros.backends.timing`; int8 only
    when ``int8_model`` is given).
    """
    if kind not in BACKENDS:
        raise ValueError(f'backend={kind!r}: must be one of {BACKENDS}')
    if kind in PEER_KINDS:
        return make_peer_backend(kind, model, input_shape, int8_model)
    if kind == 'auto' and window is not None and peers_enabled():
        timed = np.asarray(window, np.float32)
        auto = make_backend('auto', model, tuple(timed.shape), engine)
        assert isinstance(auto, AutoBackend)  # 'auto' is always the chain
        pick_fastest(auto, model, tuple(timed.shape), timed, int8_model,
                     cpu_features()['native_bf16'], cadence_s)
        return auto
    engine = engine or os.environ.get(ENGINE_ENV) or None
    if engine is not None and engine not in ENGINES:
        raise BackendUnavailable(f'engine={engine!r}: must be one of {ENGINES}')
    family = families.of_network(model)
    if engine is not None and engine not in family.engines:
        raise BackendUnavailable(f'engine={engine!r} is not offered for the {family.title} '
                                 f'(one of {tuple(family.engines)})')
    features = cpu_features()
    if kind == 'eager':
        return family.eager(model, input_shape)
    if kind == 'bf16':
        refuse_emulated_bf16(features)
    if kind in PRECISION_DTYPE:
        return _build(kind, family, model, [engine] if engine else family.auto_engines,
                      input_shape)
    engines = dict.fromkeys(([engine] if engine else []) + list(family.auto_engines))
    return auto_chain(family, model, engines, input_shape, features)


def _build(kind: str, family: 'families.Family', model: nn.Module, engines: Sequence[str],
           input_shape: Optional[Sequence[int]]) -> Backend:
    """Build precision ``kind`` with the first of ``engines`` that works."""
    notes = []
    for name in engines:
        try:
            return family.engines[name](model, PRECISION_DTYPE[kind], input_shape=input_shape)
        except Exception as exc:  # noqa: BLE001 - try the next engine, say why
            notes.append(f'{kind}/{name}: {one_line(exc)}')
    raise BackendUnavailable(f'no engine could build the {kind} backend: ' + '; '.join(notes))


def refuse_emulated_bf16(features: Dict[str, Any]) -> None:
    """Raise BackendUnavailable where bf16 would be emulated (slower than fp32)."""
    if not features['native_bf16']:
        raise BackendUnavailable(
            f'backend=bf16: this CPU has no native bf16 (AMX or AVX512-BF16; torch sees '
            f'{features["capability"]}), where bf16 is slower than fp32; use fp32 or auto')


def auto_chain(family: 'families.Family', model: nn.Module, engines: Iterable[str],
               input_shape: Optional[Sequence[int]], features: Dict[str, Any]) -> AutoBackend:
    """
    Return the AutoBackend trying each precision and engine of a family, then eager.

    One fallback order for every network family: the family's precisions in
    order (bf16 only where the CPU has it natively), each with ``engines`` in
    order, then the family's eager reference.
    """
    builders: List[Builder] = []
    for candidate in family.precisions:
        if candidate == 'bf16' and not features['native_bf16']:
            continue
        for name in engines:
            builders.append((f'{candidate}/{name}',
                             _partial(family.engines[name], model, PRECISION_DTYPE[candidate])))
    builders.append(('eager', _partial(family.eager, model)))
    auto = AutoBackend(builders, input_shape)
    if not features['native_bf16'] and 'bf16' in family.precisions:
        auto.notes.insert(0, f'bf16: no native bf16 on this CPU ({features["capability"]})')
    return auto


def _partial(cls: Callable[..., Backend], *args: Any) -> Callable[[], Backend]:
    return lambda: cls(*args)
