"""Facts about the machine and the network that every figure of the benchmark is read against."""

import os
from pathlib import Path
import platform
import time

import numpy as np
import torch
from torch import nn


def cpu_name():
    """Return the CPU model name from ``/proc/cpuinfo`` (or the platform's guess)."""
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown CPU'


#: The instruction sets that decide which backend is fast here, in the order they are reported.
ISA_FLAGS = ('sse4_2', 'avx', 'avx2', 'fma', 'avx512f', 'avx512_vnni', 'avx512_bf16', 'amx_tile',
             'amx_bf16')


def cpu_flags():
    """
    Return the CPU's SIMD flags summary, e.g. ``avx2 fma; no avx512f avx512_bf16 amx_bf16``.

    Every figure of the bench depends on them (fp32 peak, whether bf16 is
    native), so the report names the ones present and the ones missing.
    """
    flags = set()
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('flags'):
                flags = set(line.split(':', 1)[1].split())
                break
    except OSError:
        return 'unknown'
    have = [f for f in ISA_FLAGS if f in flags]
    missing = [f for f in ISA_FLAGS if f not in flags]
    return ' '.join(have) + (f'; no {" ".join(missing)}' if missing else '')


def load_average():
    """Return the 1-minute load average (other jobs share these cores), or None."""
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def peak_gflops(dtype=torch.float32, sizes=(1024, 2048), repeats=7):
    """
    Return the best GFLOP/s of square matmuls: the practical ceiling for convolutions.

    Best over sizes and ``repeats``, because other jobs on the machine only
    ever slow a run down.
    """
    best = 0.0
    for n in sizes:
        a = torch.randn(n, n).to(dtype)
        b = torch.randn(n, n).to(dtype)
        a @ b
        for _ in range(repeats):
            t0 = time.perf_counter()
            a @ b
            best = max(best, 2.0 * n ** 3 / (time.perf_counter() - t0) / 1e9)
    return best


def network_gflop(model, shape):
    """
    Count the network's GFLOP for one window: 2 x multiply-accumulates of convs and linears.

    Pooling, normalization and activations are a rounding error next to
    them (and fold away in the fast backends).
    """
    macs = []

    def hook(module, inputs, output):
        if isinstance(module, (nn.Conv2d, nn.Conv3d)):
            macs.append(output.numel() * module.weight[0].numel())
        elif isinstance(module, nn.Linear):
            macs.append(output.numel() * module.in_features)
    handles = [m.register_forward_hook(hook) for m in model.modules()
               if isinstance(m, (nn.Conv2d, nn.Conv3d, nn.Linear))]
    try:
        with torch.inference_mode():
            model(torch.zeros((1,) + tuple(shape)))
    finally:
        for handle in handles:
            handle.remove()
    return 2.0 * float(np.sum(macs)) / 1e9


def describe():
    """Return the machine facts as a dict for the report."""
    from skobj_ros.backends import cpu_features
    features = cpu_features()
    return {'cpu': cpu_name(), 'cpu_flags': cpu_flags(), 'cores': os.cpu_count(),
            'torch': torch.__version__,
            'torch_threads': torch.get_num_threads(), 'capability': features['capability'],
            'amx_bf16': features['amx_bf16'], 'avx512_bf16': features['avx512_bf16'],
            'native_bf16': features['native_bf16']}
