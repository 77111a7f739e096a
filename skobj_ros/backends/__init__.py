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

Where: :mod:`~skobj_ros.backends.base` (the interface, eager),
:mod:`~skobj_ros.backends.cpu` (CPU facts, threads, malloc tuning),
:mod:`~skobj_ros.backends.fold` (BN folding, the plan),
:mod:`~skobj_ros.backends.onednn` (the oneDNN engine),
:mod:`~skobj_ros.backends.sparse_stem` (the sparse stem kernel),
:mod:`~skobj_ros.backends.engines` (channels-last and compiled fallbacks),
:mod:`~skobj_ros.backends.cnn2d` (the 2D-CNN's engines),
:mod:`~skobj_ros.backends.auto` (names, the one engine loop, the fallback chain).
Which engines a network gets, in ``auto``'s order, is its model family's
(:mod:`skobj_ros.families`).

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
from skobj_ros.backends.auto import (AutoBackend, BACKENDS, ENGINE_ENV, ENGINES,
                                     make_backend)
from skobj_ros.backends.base import Backend, BackendUnavailable, EagerBackend, softmax
from skobj_ros.backends.cpu import cpu_features, retain_freed_memory, set_threads
from skobj_ros.backends.engines import ChannelsLastBackend, CompiledBackend, default_cache_dir
from skobj_ros.backends.fold import folded_module, plan_of
from skobj_ros.backends.onednn import CHUNK_BYTES, OneDNNBackend

__all__ = ['AutoBackend', 'Backend', 'BACKENDS', 'BackendUnavailable', 'ChannelsLastBackend',
           'CHUNK_BYTES', 'CompiledBackend', 'cpu_features', 'default_cache_dir',
           'EagerBackend', 'ENGINE_ENV', 'ENGINES', 'folded_module', 'make_backend',
           'OneDNNBackend', 'plan_of', 'retain_freed_memory', 'set_threads', 'softmax']
