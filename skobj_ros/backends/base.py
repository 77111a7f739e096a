"""
The backend interface every engine implements, and the eager reference.

A backend prepares itself for the window shape it is first called with
(``input_shape`` prepares at construction); :meth:`Backend.warmup` runs
one window so the first real one is fast. Calls are serialized by a lock, so
a backend may be built in one thread and called from another (the node's
inference thread), or from several.
"""

import threading
import time
from typing import Any, Dict, List, Optional, Sequence, Set, Tuple

import numpy as np
from numpy.typing import ArrayLike
import torch
from torch import nn

#: One window's shape, ``(C, T, H, W)`` or ``(3, H, W)``.
Shape = Tuple[int, ...]
#: A folded convolution of a plan (:func:`skobj_ros.backends.fold.plan_of`): ``weight``,
#: ``bias`` (float64 tensors), ``padding``, ``stride``, ``dilation`` (lists of ints).
ConvSpec = Dict[str, Any]
#: A bottleneck block of a plan: ``conv1``, ``conv2``, ``conv3`` and ``downsample`` (a
#: ConvSpec or None).
BlockSpec = Dict[str, Any]

#: The activation layout of the fast engines.
CHANNELS_LAST = torch.channels_last_3d


#: Every engine's precisions: dtype -> (name, largest |difference| to eager expected on
#: softmax probabilities).  The one place a precision's name and tolerance are written.
DTYPE_PRECISION = {torch.float32: ('fp32', 1e-4), torch.bfloat16: ('bf16', 2e-2)}
#: Precision name -> dtype (``'fp32'`` -> ``torch.float32``).
PRECISION_DTYPE = {name: dtype for dtype, (name, _) in DTYPE_PRECISION.items()}


#: One network input by its rank, as the shape checks name it.
INPUT_NAMES = {4: ('window', '[C, T, H, W]'), 3: ('skeleton image', '[3, H, W]')}


class BackendUnavailable(ValueError):
    """A backend cannot run on this machine or model; ``str(e)`` says why in one line."""


def precision_of(dtype: torch.dtype) -> Tuple[str, float]:
    """Return ``(name, tolerance)`` of an engine running in ``dtype``."""
    return DTYPE_PRECISION[dtype]


def softmax(logits: ArrayLike) -> np.ndarray:
    """Return softmax probabilities in float64 (stable: the maximum is subtracted first)."""
    logits = np.asarray(logits, np.float64)
    e = np.exp(logits - logits.max())
    return e / e.sum()


def onednn_precision(dtype: torch.dtype) -> Tuple[str, float]:
    """
    Check that torch's fused oneDNN convolution ops exist; return (name, tolerance) of ``dtype``.

    Both oneDNN plans (PC3D's and the 2D-CNN's) are built from these private
    ops, so a torch build without them must refuse the plan with a reason (the
    auto backend then falls back), not fail on the first window.
    """
    if not torch.backends.mkldnn.is_available():
        raise BackendUnavailable('this torch build has no oneDNN')
    ops = torch.ops.mkldnn
    if not (hasattr(ops, '_convolution_pointwise') and hasattr(ops, '_convolution_pointwise_')
            and hasattr(ops, '_reorder_convolution_weight')):
        raise BackendUnavailable('this torch build lacks the oneDNN fused convolution ops')
    return precision_of(dtype)


class Backend:
    """
    Base of all backends: shape checks, a lock, warm-up and start-up timing.

    Subclasses implement ``_prepare(shape)`` (called once per window shape)
    and ``_logits(x)`` for a ``[1, C, T, H, W]`` float32 tensor.
    """

    name = 'base'
    engine = 'none'
    #: Largest |difference| to eager expected on softmax probabilities.
    tolerance = 0.0
    #: Whether ``_logits`` takes a batch ``[N, C, T, H, W]`` as one forward pass (else
    #: :meth:`logits_batch` runs its windows one at a time).
    batched = False

    def __init__(self, model: nn.Module, input_shape: Optional[Sequence[int]] = None) -> None:
        self.model = model.eval()
        self.in_channels: Optional[int] = getattr(model, 'in_channels', None)
        self._lock = threading.Lock()
        self._prepared: Set[Shape] = set()
        #: Seconds spent preparing (packing, compiling) and in the first window.
        self.startup_s = 0.0
        if input_shape is not None:
            self.warmup(input_shape)

    #: The rank of one input: 4 for PC3D's window, 3 for the 2D-CNN's image (INPUT_NAMES).
    input_ndim = 4

    def _check(self, imgs: ArrayLike) -> np.ndarray:
        imgs = np.asarray(imgs)
        name, layout = INPUT_NAMES[self.input_ndim]
        if imgs.ndim != self.input_ndim:
            raise ValueError(f'expected one {name} {layout}, got shape {imgs.shape}')
        if self.in_channels is not None and imgs.shape[0] != self.in_channels:
            raise ValueError(f'{name} has {imgs.shape[0]} channels, the model takes '
                             f'{self.in_channels}')
        return imgs

    def _pack(self, spec: ConvSpec, size: List[int]) -> Tuple[Tuple[Any, ...], List[int]]:
        """Return a conv spec's weights packed for inputs of ``size`` and its output size."""
        raise NotImplementedError(f'{type(self).__name__} packs no weights')

    def _pack_blocks(self, blocks: Sequence[BlockSpec], size: List[int]
                     ) -> Tuple[List[Tuple[Any, ...]], List[int]]:
        """Pack the bottleneck blocks of a folded plan with ``_pack``; return them and the size."""
        packed: List[Tuple[Any, ...]] = []
        for blk in blocks:
            c1, mid = self._pack(blk['conv1'], size)
            c2, mid = self._pack(blk['conv2'], mid)
            c3, out = self._pack(blk['conv3'], mid)
            ds = self._pack(blk['downsample'], size)[0] if blk['downsample'] else None
            packed.append((c1, c2, c3, ds))
            size = out
        return packed, size

    def _ensure(self, shape: Shape) -> None:
        if shape not in self._prepared:
            t0 = time.perf_counter()
            self._prepare(shape)
            self._prepared.add(shape)
            self.startup_s += time.perf_counter() - t0

    def _prepare(self, shape: Shape) -> None:
        pass

    def _logits(self, x: torch.Tensor) -> torch.Tensor:
        """Return the logits ``[N, K]`` of windows ``x`` (float32, on this backend's layout)."""
        raise NotImplementedError(f'{type(self).__name__} must implement _logits')

    def logits(self, imgs: ArrayLike) -> np.ndarray:
        """Return the network's logits for one window ``[C, T, H, W]``, float64 numpy."""
        imgs = self._check(imgs)
        x = torch.from_numpy(np.ascontiguousarray(imgs, dtype=np.float32))[None]
        with self._lock, torch.inference_mode():
            self._ensure(tuple(imgs.shape))
            return self._logits(x)[0].double().numpy()

    def __call__(self, imgs: ArrayLike) -> np.ndarray:
        """Classify one encoded window; return softmax probabilities as float64 numpy."""
        return softmax(self.logits(imgs))

    def logits_batch(self, imgs: ArrayLike) -> np.ndarray:
        """
        Return the logits of N windows ``[N, C, T, H, W]`` as ``[N, K]`` float64 numpy.

        Windows due at the same tick (several cameras) go through one forward
        pass where the backend batches (``batched``): the small late layers
        then keep every core busy. Each row equals :meth:`logits` of that
        window up to summation order (1e-4 is the contract).
        """
        imgs = np.asarray(imgs)
        if imgs.ndim < 2 or imgs.shape[0] < 1:
            raise ValueError(f'expected a batch of windows [N, ...], got shape {imgs.shape}')
        try:
            self._check(imgs[0])
        except ValueError as exc:
            raise ValueError(f'expected a batch of windows [N, ...]: {exc}') from None
        x = torch.from_numpy(np.ascontiguousarray(imgs, dtype=np.float32))
        with self._lock, torch.inference_mode():
            self._ensure(tuple(imgs.shape[1:]))
            if not self.batched:
                return np.stack([self._logits(x[i:i + 1])[0].double().numpy()
                                 for i in range(len(x))])
            if len(x) > 1 and tuple(imgs.shape) not in self._prepared:
                self._prepare_batch(len(x), tuple(imgs.shape[1:]))
                self._prepared.add(tuple(imgs.shape))
            return self._logits(x).double().numpy()

    def probs_batch(self, imgs: ArrayLike) -> np.ndarray:
        """Classify N windows ``[N, C, T, H, W]`` at once; return ``[N, K]`` probabilities."""
        return np.stack([softmax(row) for row in self.logits_batch(imgs)])

    def _prepare_batch(self, n: int, shape: Shape) -> None:
        """Prepare for batches of ``n`` windows of ``shape`` (batched backends that pack)."""

    def warmup(self, shape: Sequence[int]) -> float:
        """Prepare for windows of ``shape`` [C, T, H, W] and run one; return its seconds."""
        shape = tuple(int(s) for s in shape)
        t0 = time.perf_counter()
        fresh = shape not in self._prepared
        probs = self(np.zeros(shape, np.float32))
        if not np.all(np.isfinite(probs)):
            raise RuntimeError(f'{self.name} backend produced non-finite output')
        elapsed = time.perf_counter() - t0
        if fresh:
            self.startup_s = elapsed
        return elapsed

    def describe(self) -> str:
        """Return a one-line summary for logs: name, engine, start-up time."""
        return f'{self.name} ({self.engine}, start-up {self.startup_s:.2f} s)'


class EagerBackend(Backend):
    """Plain PyTorch fp32 forward, the numerical reference."""

    name = 'eager'
    engine = 'eager'
    batched = True

    def _logits(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)
