"""
Process-wide memory settings for the package's entry points (no torch, no ROS).

Kept apart from the backends (``skobj_ros.backends.cpu`` re-exports it) so
light nodes (``mask_centers``) can use them without importing torch.
"""

from typing import Any


def retain_freed_memory(mmap_threshold: Any = 32 << 20, trim_threshold: Any = 128 << 20) -> bool:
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
