"""
Inference backends: one interface, ``backend(imgs [C,T,H,W]) -> probabilities``.

The node's ``backend`` parameter and ``infer-bag --backend`` take the same
names (:data:`BACKENDS`):

``eager``
    The PC3D module as written, fp32, contiguous tensors. The numerical
    reference every other backend is tested against.
``fp32``
    The same function near the CPU's fp32 limit. BatchNorm is folded into
    the convolutions (in float64), the weights are reordered once into
    oneDNN's blocked layout for the window's fixed shape, and every block
    runs as oneDNN convolutions with fused bias + ReLU and the residual add
    + ReLU fused into the branch's last convolution, on channels-last-3d
    activations; the stem's max pool runs as separable integer maxima (see
    :func:`_max_pool`), and the frame-wise front of the network (stem, pool,
    first stage) runs in chunks of frames that fit the L2 caches (see
    :class:`OneDNNBackend`). Equal to eager to ~1e-7 (summation order only).
``bf16``
    The same plan with bfloat16 weights and activations (fp32 accumulation
    inside oneDNN; mean pool and classifier in fp32), for CPUs that do bf16
    in hardware (AMX or AVX512-BF16): about 10x eager there. Elsewhere
    oneDNN would only emulate it, slower than fp32, so it is refused.
``auto``
    ``bf16`` where the CPU has it, else ``fp32``. A candidate that cannot
    be built, or fails its first window, passes to the next (bf16 ->
    fp32 -> the channels-last fallback -> eager), so a node always starts;
    ``notes`` says what was passed over.

Why not ``torch.compile`` (``engine='compile'``, kept for the benchmark):
with inductor, freezing and channels-last it runs at the same speed (its
frozen graph is the same oneDNN calls), but it needs a C++ compiler and
10-30 s per start even with its persistent cache (the FX graph cache is
bypassed for frozen graphs holding oneDNN weights), and its guards depend
on thread-local modes. The plan builds in well under a second with no
compiler and no cache. ``channels_last`` (folded BN, eager PyTorch) is the
fallback that needs only stock ops.

A backend prepares itself for the window shape it is first called with
(``input_shape`` prepares at construction); :meth:`Backend.warmup` runs
one window so the first real one is fast. Calls are serialized by a lock, so
a backend may be built in one thread and called from another (the node's
inference thread), or from several.
"""

import copy
import os
from pathlib import Path
import threading
import time

import numpy as np
from skobj_ros.backends.sparse_stem import SparseStem
import torch
from torch import nn
import torch.nn.functional as F

BACKENDS = ('auto', 'eager', 'fp32', 'bf16')

#: Ways to run the fp32 / bf16 backends; ``None`` picks the first that builds.
ENGINES = ('onednn', 'channels_last', 'compile')

#: Environment override of the engine (benchmarks, debugging).
ENGINE_ENV = 'SKOBJ_ROS_ENGINE'

_CL = torch.channels_last_3d


class BackendUnavailable(ValueError):
    """A backend cannot run on this machine or model; ``str(e)`` says why in one line."""


# --------------------------------------------------------------------------- CPU facts

def _cpuinfo_flags():
    try:
        text = Path('/proc/cpuinfo').read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith('flags'):
            return set(line.split(':', 1)[1].split())
    return set()


def cpu_features():
    """
    Return what this CPU and torch build offer for inference, as a dict.

    bf16 is *native* only with AMX or AVX512-BF16 instructions; both torch's
    own probes and ``/proc/cpuinfo`` must agree, because a VM may hide
    instructions the CPU model has.
    """
    flags = _cpuinfo_flags()
    cpu = getattr(torch, 'cpu', None)

    def probe(name):
        fn = getattr(cpu, name, None)
        try:
            return bool(fn()) if fn else False
        except Exception:  # noqa: BLE001 - a probe that fails means "not available"
            return False
    amx = probe('_is_amx_tile_supported') and 'amx_bf16' in flags
    avx512_bf16 = probe('_is_avx512_bf16_supported') and 'avx512_bf16' in flags
    return {
        'capability': torch.backends.cpu.get_cpu_capability(),
        'onednn': bool(torch.backends.mkldnn.is_available()),
        'amx_bf16': amx,
        'avx512_bf16': avx512_bf16,
        'native_bf16': amx or avx512_bf16,
        'threads': torch.get_num_threads(),
    }


def retain_freed_memory(mmap_threshold=32 << 20, trim_threshold=128 << 20):
    """
    Make glibc's malloc keep freed blocks for reuse (this process); return whether it applied.

    Every window allocates the same activations (up to ~19 MB each) and
    frees them. By default glibc serves blocks that size with fresh mmaps,
    returns them to the kernel on free, or (on a thread's own arena, like
    the node's inference thread) drops whole heaps once they are free, so
    the next window faults every page in again: ~4,800 page faults per
    bf16 window, 5-10 ms of a ~35 ms window here. With a fixed mmap
    threshold of 32 MB (glibc's maximum), a high trim threshold and one
    arena for all threads the blocks are reused (0 faults per window,
    measured); the process keeps its peak heap (one window's activations)
    instead. Process-wide and best called before any thread starts, so
    only entry points that own their process call it (the ``recognizer``
    main, ``infer-bag``), never library code that may run inside someone
    else's.
    """
    import ctypes
    import platform
    if platform.system() != 'Linux' or platform.libc_ver()[0] != 'glibc':
        return False
    try:
        libc = ctypes.CDLL('libc.so.6')
    except OSError:
        return False
    m_trim_threshold, m_mmap_threshold, m_arena_max = -1, -3, -8
    return bool(libc.mallopt(m_mmap_threshold, int(mmap_threshold))
                and libc.mallopt(m_trim_threshold, int(trim_threshold))
                and libc.mallopt(m_arena_max, 1))


def set_threads(num_threads):
    """Set torch's intra-op threads; 0 keeps torch's default (one per core)."""
    if num_threads > 0:
        torch.set_num_threads(int(num_threads))


# --------------------------------------------------------------------------- the interface

def _softmax64(logits):
    logits = np.asarray(logits, np.float64)
    e = np.exp(logits - logits.max())
    return e / e.sum()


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

    def __init__(self, model, input_shape=None):
        self.model = model.eval()
        self.in_channels = getattr(model, 'in_channels', None)
        self._lock = threading.Lock()
        self._prepared = set()
        #: Seconds spent preparing (packing, compiling) and in the first window.
        self.startup_s = 0.0
        if input_shape is not None:
            self.warmup(input_shape)

    def _check(self, imgs):
        imgs = np.asarray(imgs)
        if imgs.ndim != 4:
            raise ValueError(f'expected one window [C, T, H, W], got shape {imgs.shape}')
        if self.in_channels is not None and imgs.shape[0] != self.in_channels:
            raise ValueError(f'window has {imgs.shape[0]} channels, the model takes '
                             f'{self.in_channels}')
        return imgs

    def _ensure(self, shape):
        if shape not in self._prepared:
            t0 = time.perf_counter()
            self._prepare(shape)
            self._prepared.add(shape)
            self.startup_s += time.perf_counter() - t0

    def _prepare(self, shape):
        pass

    def logits(self, imgs):
        """Return the network's logits for one window ``[C, T, H, W]``, float64 numpy."""
        imgs = self._check(imgs)
        x = torch.from_numpy(np.ascontiguousarray(imgs, dtype=np.float32))[None]
        with self._lock, torch.inference_mode():
            self._ensure(tuple(imgs.shape))
            return self._logits(x)[0].double().numpy()

    def __call__(self, imgs):
        """Classify one encoded window; return softmax probabilities as float64 numpy."""
        return _softmax64(self.logits(imgs))

    def warmup(self, shape):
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

    def describe(self):
        """Return a one-line summary for logs: name, engine, start-up time."""
        return f'{self.name} ({self.engine}, start-up {self.startup_s:.2f} s)'


class EagerBackend(Backend):
    """Plain PyTorch fp32 forward, the numerical reference."""

    name = 'eager'
    engine = 'eager'

    def _logits(self, x):
        return self.model(x)


# --------------------------------------------------------------------------- model plan

def _fold(convbn):
    """Return (weight, bias) of conv followed by eval BatchNorm, in float64."""
    conv, bn = convbn.conv, convbn.bn
    scale = bn.weight.detach().double() / torch.sqrt(bn.running_var.detach().double() + bn.eps)
    weight = conv.weight.detach().double() * scale.view(-1, 1, 1, 1, 1)
    bias = bn.bias.detach().double() - bn.running_mean.detach().double() * scale
    if conv.bias is not None:
        bias = bias + conv.bias.detach().double() * scale
    return weight, bias


def _is_convbn(module, relu):
    conv = getattr(module, 'conv', None)
    bn = getattr(module, 'bn', None)
    return (isinstance(conv, nn.Conv3d) and isinstance(bn, nn.BatchNorm3d)
            and conv.groups == 1 and conv.padding_mode == 'zeros'
            and isinstance(conv.padding, tuple) and bn.track_running_stats
            and (isinstance(getattr(module, 'relu', None), nn.ReLU) if relu
                 else getattr(module, 'relu', None) is None))


def plan_of(model):
    """
    Describe PC3D as a flat list of folded convolutions; raise BackendUnavailable if not PC3D.

    The fast engines re-implement the network's forward from this plan, so
    the plan checks every structural assumption it makes (stem + max pool,
    bottlenecks whose last conv has no ReLU, mean pool + linear head) rather
    than silently computing something else for a changed model.
    """
    try:
        backbone, head = model.backbone, model.cls_head
        stem, pool = backbone.conv1, backbone.maxpool
        blocks = [blk for name in backbone.res_layers for blk in getattr(backbone, name)]
        fc = head.fc_cls
    except AttributeError as exc:
        raise BackendUnavailable(f'not a PC3D network ({exc})') from None
    ok = (_is_convbn(stem, True) and isinstance(pool, nn.MaxPool3d) and isinstance(fc, nn.Linear)
          and not pool.ceil_mode and pool.dilation in (1, (1, 1, 1)) and not pool.return_indices)
    for blk in blocks:
        ok = ok and all(_is_convbn(getattr(blk, n, None), r)
                        for n, r in (('conv1', True), ('conv2', True), ('conv3', False)))
        ok = ok and (blk.downsample is None or _is_convbn(blk.downsample, False))
        ok = ok and isinstance(getattr(blk, 'relu', None), nn.ReLU)
    if not ok:
        raise BackendUnavailable('PC3D structure differs from what the fused plan implements')

    def conv(convbn):
        weight, bias = _fold(convbn)
        c = convbn.conv
        return {'weight': weight, 'bias': bias, 'padding': list(c.padding),
                'stride': list(c.stride), 'dilation': list(c.dilation)}
    return {
        'stem': conv(stem),
        'pool': {'kernel_size': _triple(pool.kernel_size), 'stride': _triple(pool.stride),
                 'padding': _triple(pool.padding)},
        'blocks': [{'conv1': conv(b.conv1), 'conv2': conv(b.conv2), 'conv3': conv(b.conv3),
                    'downsample': conv(b.downsample) if b.downsample is not None else None}
                   for b in blocks],
        'fc_weight': fc.weight.detach().float().clone(),
        'fc_bias': fc.bias.detach().float().clone(),
    }


def _triple(value):
    return tuple(value) if isinstance(value, (tuple, list)) else (value,) * 3


def _out_size(size, spec, out_channels):
    kernel = spec['weight'].shape[2:]
    spatial = [(size[2 + i] + 2 * spec['padding'][i] - spec['dilation'][i] * (kernel[i] - 1)
                - 1) // spec['stride'][i] + 1 for i in range(3)]
    return [size[0], out_channels] + spatial


_BITS = {torch.float32: torch.int32, torch.bfloat16: torch.int16}


def _max_pool(x, pool):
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
        return _max_pool(x.view(_BITS[x.dtype]), pool).view(x.dtype)
    for dim, k in ((-1, kw), (-2, kh)):
        x = _max_along(x, dim, k)
    return x


def _max_along(x, dim, k):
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


def _frame_wise(spec):
    """Return whether a conv (or pool) spec mixes nothing across frames."""
    kernel_t = spec['weight'].shape[2] if 'weight' in spec else spec['kernel_size'][0]
    return kernel_t == 1 and spec['stride'][0] == 1 and spec['padding'][0] == 0


def _pool_spec(pool):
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

    def __init__(self, model, dtype=torch.float32, input_shape=None, chunk_frames=None,
                 sparse_stem=True):
        if not torch.backends.mkldnn.is_available():
            raise BackendUnavailable('this torch build has no oneDNN')
        ops = torch.ops.mkldnn
        if not (hasattr(ops, '_convolution_pointwise') and hasattr(ops, '_convolution_pointwise_')
                and hasattr(ops, '_reorder_convolution_weight')):
            raise BackendUnavailable('this torch build lacks the oneDNN fused convolution ops')
        self.dtype = dtype
        self.name = 'bf16' if dtype == torch.bfloat16 else 'fp32'
        self.tolerance = 2e-2 if dtype == torch.bfloat16 else 1e-4
        self.plan = plan_of(model)
        self.chunk_frames = chunk_frames
        #: The sparse stem kernel (None: dense stem only); ``stem_note`` says why not.
        self.sparse, self.stem_note = None, 'disabled' if not sparse_stem else None
        if sparse_stem:
            try:
                self.sparse = SparseStem(self.plan['stem'], self.plan['pool'], dtype)
            except ValueError as exc:
                self.stem_note = str(exc)
        #: Windows whose stem ran sparse / dense (a dense input goes dense).
        self.stem_counts = {'sparse': 0, 'dense': 0}
        self._stem_out = {}
        # Leading blocks that mix nothing across frames (the stem and pool must not either).
        self.front = 0
        if _frame_wise(self.plan['stem']) and _frame_wise(self.plan['pool']):
            for blk in self.plan['blocks']:
                if not all(_frame_wise(c) for c in blk.values() if c is not None):
                    break
                self.front += 1
        self._packed = {}
        super().__init__(model, input_shape)

    def describe(self):
        """Return a one-line summary for logs: name, engine, stem, start-up time."""
        stem = 'sparse stem' if self.sparse is not None else f'dense stem ({self.stem_note})'
        return f'{self.name} ({self.engine}, {stem}, start-up {self.startup_s:.2f} s)'

    def _pack(self, spec, size):
        weight = spec['weight'].to(self.dtype).contiguous(memory_format=_CL)
        args = (spec['padding'], spec['stride'], spec['dilation'], 1)
        packed = torch.ops.mkldnn._reorder_convolution_weight(weight, *args, list(size))
        bias = spec['bias'].to(self.dtype)
        return (packed, bias) + args, _out_size(size, spec, weight.shape[0])

    def _pack_blocks(self, blocks, size):
        packed = []
        for blk in blocks:
            c1, mid = self._pack(blk['conv1'], size)
            c2, mid = self._pack(blk['conv2'], mid)
            c3, out = self._pack(blk['conv3'], mid)
            ds = self._pack(blk['downsample'], size)[0] if blk['downsample'] else None
            packed.append((c1, c2, c3, ds))
            size = out
        return packed, size

    def _front_sizes(self, size):
        """Return the output sizes of the stem, pool and every front conv for input ``size``."""
        stem = self.plan['stem']
        sizes = [_out_size(size, stem, stem['weight'].shape[0])]
        sizes.append(_out_size(sizes[-1], _pool_spec(self.plan['pool']), sizes[-1][1]))
        for blk in self.plan['blocks'][:self.front]:
            for name in ('conv1', 'conv2', 'conv3'):
                sizes.append(_out_size(sizes[-1], blk[name], blk[name]['weight'].shape[0]))
        return sizes

    def _chunks(self, shape):
        """Return the frame ranges the front runs on for windows of ``shape``."""
        frames = shape[1]
        limit = self.chunk_frames
        if limit is None:
            per_frame = max(np.prod(s[1:]) for s in self._front_sizes([1] + list(shape)))
            per_frame *= torch.empty(0, dtype=self.dtype).element_size() / frames
            limit = CHUNK_BYTES // per_frame
        count = -(-frames // max(1, int(limit)))
        bounds = [round(i * frames / count) for i in range(count + 1)]
        return list(zip(bounds[:-1], bounds[1:]))

    def _prepare(self, shape):
        chunks = self._chunks(shape)
        fronts = {}
        # The dense stem's chunk sizes, and the whole window for the sparse stem.
        sizes = {end - start for start, end in chunks} | ({shape[1]} if self.sparse else set())
        for frames in sizes:
            size = [1, shape[0], frames] + list(shape[2:])
            stem, size = self._pack(self.plan['stem'], size)
            size = _out_size(size, _pool_spec(self.plan['pool']), size[1])
            fronts[frames] = (stem, self._pack_blocks(self.plan['blocks'][:self.front], size)[0])
        # The back (from the first block that mixes frames) sees the whole window.
        size = self._front_sizes([1] + list(shape))[-1]
        back = self._pack_blocks(self.plan['blocks'][self.front:], size)[0]
        self._packed[shape] = (chunks, fronts, back)
        if self.sparse is not None:
            self._stem_out[shape] = self.sparse.new_out(*shape[1:])

    @staticmethod
    def _blocks(x, blocks):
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

    def _front(self, x, packed):
        stem, blocks = packed
        x = torch.ops.mkldnn._convolution_pointwise(x, *stem, 'relu', [], '')
        return self._blocks(_max_pool(x, self.plan['pool']), blocks)

    def _front_chunks(self, x, chunks, fronts):
        """Run the stem, pool and frame-wise blocks: whole with the sparse stem, else chunked."""
        frames = x.shape[2]
        if self.sparse is not None and self.sparse.worth_it(x, 0, frames):
            self.stem_counts['sparse'] += 1
            stem = self.sparse(x, 0, frames, out=self._stem_out[tuple(x.shape[1:])])
            return self._blocks(stem, fronts[frames][1])
        self.stem_counts['dense'] += 1
        # dtype first (a plain vectorized pass), then the transposing copy on the smaller
        # type; a frame range of a channels-last tensor is one dense block of memory.
        x = x.to(self.dtype).contiguous(memory_format=_CL)
        outs = [self._front(x[:, :, a:b], fronts[b - a]) for a, b in chunks]
        if len(outs) == 1:
            return outs[0]
        return torch.cat(outs, dim=2).contiguous(memory_format=_CL)

    def _logits(self, x):
        chunks, fronts, back = self._packed[tuple(x.shape[1:])]
        x = self._blocks(self._front_chunks(x, chunks, fronts), back)
        features = x.float().mean(dim=(2, 3, 4))
        return F.linear(features, self.plan['fc_weight'], self.plan['fc_bias'])


# --------------------------------------------------------------------------- fallback engines

def folded_module(model):
    """Return a copy of ``model`` with BatchNorm folded into the convolutions, channels-last."""
    plan_of(model)  # refuse models the folding below would get wrong
    folded = copy.deepcopy(model).eval()
    for module in folded.modules():
        if isinstance(getattr(module, 'bn', None), nn.BatchNorm3d):
            weight, bias = _fold(module)
            old = module.conv
            conv = nn.Conv3d(old.in_channels, old.out_channels, old.kernel_size, old.stride,
                             old.padding, old.dilation, bias=True)
            with torch.no_grad():
                conv.weight.copy_(weight)
                conv.bias.copy_(bias)
            module.conv = conv
            module.bn = nn.Identity()
    return folded.to(memory_format=_CL)


class ChannelsLastBackend(Backend):
    """
    The folded model in eager PyTorch on channels-last-3d tensors.

    Needs nothing beyond stock torch ops, so it is the fast engines'
    fallback; about 1.5x eager in fp32, 3x in bf16.
    """

    engine = 'channels_last'

    def __init__(self, model, dtype=torch.float32, input_shape=None):
        self.dtype = dtype
        self.name = 'bf16' if dtype == torch.bfloat16 else 'fp32'
        self.tolerance = 2e-2 if dtype == torch.bfloat16 else 1e-4
        folded = folded_module(model)
        self.backbone = folded.backbone.to(dtype)
        self.fc = folded.cls_head.fc_cls.float()
        super().__init__(model, input_shape)

    def _logits(self, x):
        x = self.backbone(x.to(self.dtype, memory_format=_CL))
        return self.fc(x.float().mean(dim=(2, 3, 4)))


def default_cache_dir():
    """Return the persistent compile cache, ``$XDG_CACHE_HOME/skobj_ros/inductor``."""
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return os.path.join(base, 'skobj_ros', 'inductor')


class CompiledBackend(Backend):
    """
    ``torch.compile`` (inductor, freezing, channels-last; bf16 by autocast).

    Compiled kernels go to a persistent cache (:func:`default_cache_dir`, or
    ``TORCHINDUCTOR_CACHE_DIR`` if set) so a second start skips the C++ builds.
    The mode guards (inference mode, autocast) are thread-local, so every
    call enters the same modes as the compiling call did.
    """

    engine = 'compile'

    def __init__(self, model, dtype=torch.float32, input_shape=None, cache_dir=None):
        import shutil
        if not (shutil.which(os.environ.get('CXX', 'g++')) or shutil.which('c++')):
            raise BackendUnavailable('torch.compile needs a C++ compiler (none found)')
        os.environ.setdefault('TORCHINDUCTOR_CACHE_DIR', cache_dir or default_cache_dir())
        import torch._inductor.config as inductor_config
        inductor_config.freezing = True
        inductor_config.fx_graph_cache = True
        self.dtype = dtype
        self.name = 'bf16' if dtype == torch.bfloat16 else 'fp32'
        self.tolerance = 2e-2 if dtype == torch.bfloat16 else 1e-4
        net = copy.deepcopy(model).eval().to(memory_format=_CL)
        self._compiled = torch.compile(net, backend='inductor', dynamic=False)
        super().__init__(model, input_shape)

    def _logits(self, x):
        x = x.contiguous(memory_format=_CL)
        if self.dtype == torch.bfloat16:
            with torch.autocast('cpu', dtype=torch.bfloat16):
                return self._compiled(x).float()
        return self._compiled(x)


_ENGINE_CLASSES = {'onednn': OneDNNBackend, 'channels_last': ChannelsLastBackend,
                   'compile': CompiledBackend}


# --------------------------------------------------------------------------- factory

def _build(kind, model, engine, input_shape):
    """Build ``kind`` ('fp32'/'bf16') with the first engine that works; return (backend, notes)."""
    dtype = torch.bfloat16 if kind == 'bf16' else torch.float32
    engines = [engine] if engine else ['onednn', 'channels_last']
    notes = []
    for name in engines:
        try:
            return _ENGINE_CLASSES[name](model, dtype, input_shape=input_shape), notes
        except Exception as exc:  # noqa: BLE001 - try the next engine, say why
            notes.append(_one_line(f'{kind}/{name}', exc))
    raise BackendUnavailable(f'no engine could build the {kind} backend: ' + '; '.join(notes))


def _one_line(what, exc):
    text = str(exc).strip().splitlines()
    return f'{what}: {type(exc).__name__}: {text[0] if text else ""}'


class AutoBackend:
    """
    The first of a chain of backends that builds and runs its first window.

    Built lazily (without ``input_shape``), a backend meets its window shape
    only at the first call, so a failure there moves on to the next
    candidate instead of failing the node; after one good window errors
    propagate as usual.
    """

    def __init__(self, builders, input_shape=None):
        self._builders = list(builders)
        self._lock = threading.Lock()
        self._proven = False
        self.notes = []
        self.current = None
        self._next()
        if input_shape is not None:
            self.warmup(input_shape)

    def _next(self):
        while self._builders:
            kind, build = self._builders.pop(0)
            try:
                self.current = build()
                return
            except Exception as exc:  # noqa: BLE001 - fall back to the next candidate
                self.notes.append(_one_line(kind, exc))
        raise BackendUnavailable('no backend works here: ' + '; '.join(self.notes))

    @property
    def name(self):
        """Name of the backend in use (``bf16``, ``fp32`` or ``eager``)."""
        return self.current.name

    @property
    def engine(self):
        """Engine of the backend in use."""
        return self.current.engine

    @property
    def tolerance(self):
        """Tolerance of the backend in use against eager."""
        return self.current.tolerance

    @property
    def startup_s(self):
        """Start-up seconds of the backend in use."""
        return self.current.startup_s

    def _first(self, run):
        with self._lock:
            while True:
                try:
                    result = run(self.current)
                    self._proven = True
                    return result
                except ValueError:
                    raise  # the caller's window is wrong, not the backend
                except Exception as exc:  # noqa: BLE001 - fall back to the next candidate
                    self.notes.append(_one_line(f'{self.current.name}/{self.current.engine}',
                                                exc))
                    self._next()

    def __call__(self, imgs):
        """Classify one window with the current backend, falling back on a first failure."""
        if self._proven:
            return self.current(imgs)

        def run(backend):
            probs = backend(imgs)
            if not np.all(np.isfinite(probs)):
                raise RuntimeError('non-finite output')
            return probs
        return self._first(run)

    def warmup(self, shape):
        """Prepare and run one window of ``shape``; return its seconds."""
        return self._first(lambda backend: backend.warmup(shape))

    def logits(self, imgs):
        """Return the chosen backend's logits for one window, float64 numpy."""
        if not self._proven:
            self(imgs)
        return self.current.logits(imgs)

    def describe(self):
        """Return a one-line summary for logs, with the fallbacks taken."""
        text = f'auto -> {self.current.describe()}'
        return text + (f'; passed over: {"; ".join(self.notes)}' if self.notes else '')


def make_backend(kind, model, input_shape=None, engine=None):
    """
    Return the backend called ``kind``; ``auto`` picks the fastest that works here.

    ``input_shape`` ([C, T, H, W], e.g. ``(meta.in_channels, meta.clip_len,
    *meta.heatmap_size)``) prepares and runs one window now, so start-up
    cost is paid here and reported in ``backend.startup_s``; without it the
    first call pays it (the node's warm-up window). ``engine`` (or the
    ``SKOBJ_ROS_ENGINE`` environment variable) forces one of :data:`ENGINES`
    for fp32 / bf16. Every backend has ``name`` (``eager``, ``fp32`` or
    ``bf16``: what ``auto`` chose), ``engine`` and ``describe()``.
    """
    if kind not in BACKENDS:
        raise ValueError(f'backend={kind!r}: must be one of {BACKENDS}')
    engine = engine or os.environ.get(ENGINE_ENV) or None
    if engine is not None and engine not in ENGINES:
        raise ValueError(f'engine={engine!r}: must be one of {ENGINES}')
    features = cpu_features()
    if kind == 'eager':
        return EagerBackend(model, input_shape)
    if kind == 'bf16' and not features['native_bf16']:
        raise BackendUnavailable(
            f'backend=bf16: this CPU has no native bf16 (AMX or AVX512-BF16; torch sees '
            f'{features["capability"]}), where bf16 is slower than fp32; use fp32 or auto')
    if kind in ('fp32', 'bf16'):
        return _build(kind, model, engine, input_shape)[0]

    builders = []
    kinds = (['bf16'] if features['native_bf16'] else []) + ['fp32']
    for candidate in kinds:
        dtype = torch.bfloat16 if candidate == 'bf16' else torch.float32
        for name in dict.fromkeys(([engine] if engine else []) + ['onednn', 'channels_last']):
            builders.append((f'{candidate}/{name}',
                             _partial(_ENGINE_CLASSES[name], model, dtype)))
    builders.append(('eager', _partial(EagerBackend, model)))
    auto = AutoBackend(builders, input_shape)
    if not features['native_bf16']:
        auto.notes.insert(0, f'bf16: no native bf16 on this CPU ({features["capability"]})')
    return auto


def _partial(cls, *args):
    return lambda: cls(*args)
