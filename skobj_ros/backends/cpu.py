"""CPU facts and process tuning for inference: features, malloc reuse, thread count."""

from pathlib import Path
from typing import Any, Dict, Set

from skobj_ros.core.memory import retain_freed_memory  # noqa: F401 (re-exported)
import torch


def _cpuinfo_flags() -> Set[str]:
    try:
        text = Path('/proc/cpuinfo').read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith('flags'):
            return set(line.split(':', 1)[1].split())
    return set()


def cpu_features() -> Dict[str, Any]:
    """
    Return what this CPU and torch build offer for inference, as a dict.

    bf16 is *native* only with AMX or AVX512-BF16 instructions; both torch's
    own probes and ``/proc/cpuinfo`` must agree, because a VM may hide
    instructions the CPU model has.
    """
    flags = _cpuinfo_flags()
    cpu = getattr(torch, 'cpu', None)

    def probe(name: str) -> bool:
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


def set_threads(num_threads: int) -> None:
    """Set torch's intra-op threads; 0 keeps torch's default (one per core)."""
    if num_threads > 0:
        torch.set_num_threads(int(num_threads))
