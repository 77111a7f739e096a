"""
The ``fp32`` / ``bf16`` backends' main engine: the folded plan as oneDNN fused convolutions.

BatchNorm is folded into the convolutions (in float64,
:mod:`skobj_ros.backends.fold`), the weights are reordered once into
oneDNN's blocked layout for the window's fixed shape, and every block runs
as oneDNN convolutions with fused bias + ReLU and the residual add + ReLU
fused into the branch's last convolution, on channels-last-3d activations;
the stem's max pool runs as separable integer maxima (see
:func:`max_pool`), and the frame-wise front of the network (stem, pool,
first stage) runs in chunks of frames that fit the L2 caches (see
:class:`OneDNNBackend`). Equal to eager to ~1e-7 (summation order only).
"""

from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from skobj_ros.backends.base import Backend, CHANNELS_LAST, ConvSpec, onednn_precision, Shape
from skobj_ros.backends.fold import conv_out_size, plan_of
from skobj_ros.backends.sparse_stem import SparseStem
import torch
from torch import nn
import torch.nn.functional as F

#: Packed weights of one convolution: the arguments of ``_convolution_pointwise`` after ``x``.
Packed = Tuple[Any, ...]
#: Packed bottleneck blocks: ``(conv1, conv2, conv3, downsample or None)``.
PackedBlocks = List[Tuple[Any, ...]]
#: The frame ranges ``[start, end)`` the front runs on.
Chunks = List[Tuple[int, int]]


_BITS = {torch.float32: torch.int32, torch.bfloat16: torch.int16}


def max_pool(x: torch.Tensor, pool: Dict[str, Any]) -> torch.Tensor:
    """
    Max pool of a ReLU output; separable maxima for PC3D's 1x3x3 / stride 1 pool.

    aten's max_pool3d computes argmax indices on CPU and is 4-10x slower on
    channels-last tensors than a few ``torch.maximum`` passes (pairwise
    maxima along W, then along H). The maxima run on the bits as integers,
    which is fully vectorized where bf16 maxima are not: the bit patterns
    of non-negative IEEE floats order like their values, and the input is
    >= 0 because it follows the stem's ReLU (the plan checks the ReLU is
    there). Odd kernels other than 3 zero-pad, exact for the same reason.
    """
    kt, kh, kw = pool['kernel_size']
    if not (kt == 1 and pool['stride'] == (1, 1, 1) and kh % 2 and kw % 2
            and pool['padding'] == (0, kh // 2, kw // 2)):
        return F.max_pool3d(x, pool['kernel_size'], pool['stride'], pool['padding'])
    if x.dtype in _BITS:
        return max_pool(x.view(_BITS[x.dtype]), pool).view(x.dtype)
    for dim, k in ((-1, kw), (-2, kh)):
        x = _max_along(x, dim, k)
    return x


def _max_along(x: torch.Tensor, dim: int, k: int) -> torch.Tensor:
    """Return the centered running maximum of width ``k`` (odd) along ``dim``, borders clipped."""
    n = x.shape[dim]
    if k == 1:
        return x
    if k == 3 and n >= 2:
        # Pairwise maxima once, then the max of neighbouring pairs: two passes, no padding.
        pairs = torch.maximum(x.narrow(dim, 0, n - 1), x.narrow(dim, 1, n - 1))
        out = torch.empty_like(x)
        out.narrow(dim, 0, 1).copy_(pairs.narrow(dim, 0, 1))
        out.narrow(dim, n - 1, 1).copy_(pairs.narrow(dim, n - 2, 1))
        if n > 2:
            torch.maximum(pairs.narrow(dim, 0, n - 2), pairs.narrow(dim, 1, n - 2),
                          out=out.narrow(dim, 1, n - 2))
        return out
    half = k // 2
    pad = [0, 0] * (-dim - 1) + [half, half]
    padded = F.pad(x, pad)
    out = padded.narrow(dim, 0, n).clone()
    for j in range(1, k):
        torch.maximum(out, padded.narrow(dim, j, n), out=out)
    return out


# --------------------------------------------------------------------------- oneDNN engine

#: Bytes of the largest activation of one chunk of frames (see OneDNNBackend): about
#: what the two cores' L2 caches hold; measured best here (16 frames bf16, 8 fp32).
CHUNK_BYTES = 3.5e6


def _frame_wise(spec: Dict[str, Any]) -> bool:
    """Return whether a conv (or pool) spec mixes nothing across frames."""
    kernel_t = spec['weight'].shape[2] if 'weight' in spec else spec['kernel_size'][0]
    return kernel_t == 1 and spec['stride'][0] == 1 and spec['padding'][0] == 0


def _pool_spec(pool: Dict[str, Any]) -> ConvSpec:
    return {'weight': torch.empty(1, 1, *pool['kernel_size']), 'padding': list(pool['padding']),
            'stride': list(pool['stride']), 'dilation': [1, 1, 1]}


class OneDNNBackend(Backend):
    """
    The plan as oneDNN fused convolutions with pre-packed weights (see module doc).

    ``torch.ops.mkldnn._convolution_pointwise`` is the op inductor emits for
    frozen convolutions; calling it directly gives inductor's speed without
    compiling anything.

    The stem, its pool and the first stage look at one frame at a time
    (kernels 1 x k x k) and hold the largest activations (56 x 56 and
    28 x 28 maps), which stream through memory when all frames go at once.
    With the dense stem they run in chunks of frames small enough for the
    L2 caches (:data:`CHUNK_BYTES`; ``chunk_frames`` overrides), which
    saves 15-20 % of a window; results are the same up to summation order,
    because every frame sees the same arithmetic. A window the sparse stem
    takes (see :mod:`skobj_ros.backends.sparse_stem`) runs whole instead: its stem
    output is written once, in order, and chunks then cost more than they
    save (measured bf16 28.3 vs 31.2 ms, fp32 109.5 vs 119.9 ms per window).
    """

    engine = 'onednn'
    batched = True

    def __init__(self, model: nn.Module, dtype: torch.dtype = torch.float32,
                 input_shape: Optional[Sequence[int]] = None,
                 chunk_frames: Optional[int] = None, sparse_stem: bool = True) -> None:
        self.name, self.tolerance = onednn_precision(dtype)
        self.dtype = dtype
        self.plan = plan_of(model)
        self.chunk_frames = chunk_frames
        #: The sparse stem kernel (None: dense stem only); ``stem_note`` says why not.
        self.sparse: Optional[SparseStem] = None
        self.stem_note: Optional[str] = 'disabled' if not sparse_stem else None
        if sparse_stem:
            try:
                self.sparse = SparseStem(self.plan['stem'], self.plan['pool'], dtype)
            except ValueError as exc:
                self.stem_note = str(exc)
        #: Windows whose stem ran sparse / dense (a dense input goes dense).
        self.stem_counts = {'sparse': 0, 'dense': 0}
        self._stem_out: Dict[Shape, torch.Tensor] = {}
        # Leading blocks that mix nothing across frames (the stem and pool must not either).
        self.front = 0
        if _frame_wise(self.plan['stem']) and _frame_wise(self.plan['pool']):
            for blk in self.plan['blocks']:
                if not all(_frame_wise(c) for c in blk.values() if c is not None):
                    break
                self.front += 1
        self._packed: Dict[Shape, Tuple[Chunks, Dict[int, Tuple[Packed, PackedBlocks]],
                                        PackedBlocks]] = {}
        super().__init__(model, input_shape)

    def describe(self) -> str:
        """Return a one-line summary for logs: name, engine, stem, start-up time."""
        stem = 'sparse stem' if self.sparse is not None else f'dense stem ({self.stem_note})'
        return f'{self.name} ({self.engine}, {stem}, start-up {self.startup_s:.2f} s)'

    def _pack(self, spec: ConvSpec, size: List[int]) -> Tuple[Packed, List[int]]:
        weight = spec['weight'].to(self.dtype).contiguous(memory_format=CHANNELS_LAST)
        args = (spec['padding'], spec['stride'], spec['dilation'], 1)
        packed = torch.ops.mkldnn._reorder_convolution_weight(weight, *args, list(size))
        bias = spec['bias'].to(self.dtype)
        return (packed, bias) + args, conv_out_size(size, spec, weight.shape[0])

    def _front_sizes(self, size: List[int]) -> List[List[int]]:
        """Return the output sizes of the stem, pool and every front conv for input ``size``."""
        stem = self.plan['stem']
        sizes = [conv_out_size(size, stem, stem['weight'].shape[0])]
        sizes.append(conv_out_size(sizes[-1], _pool_spec(self.plan['pool']), sizes[-1][1]))
        for blk in self.plan['blocks'][:self.front]:
            for name in ('conv1', 'conv2', 'conv3'):
                sizes.append(conv_out_size(sizes[-1], blk[name], blk[name]['weight'].shape[0]))
        return sizes

    def _chunks(self, shape: Shape) -> Chunks:
        """Return the frame ranges the front runs on for windows of ``shape``."""
        frames = shape[1]
        limit = self.chunk_frames
        if limit is None:
            per_frame = (float(max(np.prod(s[1:]) for s in self._front_sizes([1] + list(shape))))
                         * (torch.empty(0, dtype=self.dtype).element_size() / frames))
            limit = int(CHUNK_BYTES // per_frame)
        count = -(-frames // max(1, int(limit)))
        bounds = [round(i * frames / count) for i in range(count + 1)]
        return list(zip(bounds[:-1], bounds[1:]))

    def _prepare(self, shape: Shape) -> None:
        self._prepare_batch(1, shape)

    def _prepare_batch(self, n: int, shape: Shape) -> None:
        """Pack the weights for batches of ``n`` windows of ``shape`` (oneDNN picks per size)."""
        chunks = self._chunks(shape)
        fronts: Dict[int, Tuple[Packed, PackedBlocks]] = {}
        # The dense stem's chunk sizes, and the whole window for the sparse stem.
        sizes = {end - start for start, end in chunks} | ({shape[1]} if self.sparse else set())
        for frames in sizes:
            size = [n, shape[0], frames] + list(shape[2:])
            stem, size = self._pack(self.plan['stem'], size)
            size = conv_out_size(size, _pool_spec(self.plan['pool']), size[1])
            fronts[frames] = (stem, self._pack_blocks(self.plan['blocks'][:self.front], size)[0])
        # The back (from the first block that mixes frames) sees the whole window.
        size = self._front_sizes([n] + list(shape))[-1]
        back = self._pack_blocks(self.plan['blocks'][self.front:], size)[0]
        self._packed[(n,) + shape] = (chunks, fronts, back)
        if self.sparse is not None:
            self._stem_out[(n,) + shape] = torch.stack(
                [self.sparse.new_out(*shape[1:]) for _ in range(n)])

    @staticmethod
    def _blocks(x: torch.Tensor, blocks: PackedBlocks) -> torch.Tensor:
        conv = torch.ops.mkldnn._convolution_pointwise
        conv_add_relu = torch.ops.mkldnn._convolution_pointwise_.binary
        for c1, c2, c3, ds in blocks:
            identity = x if ds is None else conv(x, *ds, 'none', [], '')
            y = conv(x, *c1, 'relu', [], '')
            y = conv(y, *c2, 'relu', [], '')
            # identity = relu(identity + conv3(y)), in place: ``identity`` is this backend's
            # own tensor (a stem output, a projection or a block output), never the caller's.
            x = conv_add_relu(identity, y, *c3, 'add', 1.0, 'relu', [], '')
        return x

    def _front(self, x: torch.Tensor, packed: Tuple[Packed, PackedBlocks]) -> torch.Tensor:
        stem, blocks = packed
        x = torch.ops.mkldnn._convolution_pointwise(x, *stem, 'relu', [], '')
        return self._blocks(max_pool(x, self.plan['pool']), blocks)

    def _front_chunks(self, x: torch.Tensor, chunks: Chunks,
                      fronts: Dict[int, Tuple[Packed, PackedBlocks]]) -> torch.Tensor:
        """Run the stem, pool and frame-wise blocks: whole with the sparse stem, else chunked."""
        frames, n = x.shape[2], x.shape[0]
        if self.sparse is not None and all(self.sparse.worth_it(w, 0, frames) for w in x):
            self.stem_counts['sparse'] += n
            # [N, T, H, W, O]: each window's stem writes its own slice, together one
            # channels-last-3d batch.
            out = self._stem_out[tuple(x.shape)]
            for w, o in zip(x, out):
                self.sparse(w, 0, frames, out=o)
            return self._blocks(out.permute(0, 4, 1, 2, 3), fronts[frames][1])
        self.stem_counts['dense'] += n
        # dtype first (a plain vectorized pass), then the transposing copy on the smaller
        # type; a frame range of a channels-last tensor is one dense block of memory
        # (of a batch, one block per window: copied together).
        x = x.to(self.dtype).contiguous(memory_format=CHANNELS_LAST)
        if n > 1 and len(chunks) > 1:
            outs = [self._front(x[:, :, a:b].contiguous(memory_format=CHANNELS_LAST),
                                fronts[b - a]) for a, b in chunks]
        else:
            outs = [self._front(x[:, :, a:b], fronts[b - a]) for a, b in chunks]
        if len(outs) == 1:
            return outs[0]
        return torch.cat(outs, dim=2).contiguous(memory_format=CHANNELS_LAST)

    def _logits(self, x: torch.Tensor) -> torch.Tensor:
        chunks, fronts, back = self._packed[tuple(x.shape)]
        x = self._blocks(self._front_chunks(x, chunks, fronts), back)
        features = x.float().mean(dim=(2, 3, 4))
        return F.linear(features, self.plan['fc_weight'], self.plan['fc_bias'])
