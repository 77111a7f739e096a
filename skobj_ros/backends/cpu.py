"""CPU facts and process tuning for inference: features, malloc reuse, thread count."""

from pathlib import Path

import torch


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
