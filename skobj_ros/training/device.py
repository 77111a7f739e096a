"""
Where and how a training or evaluation run computes: device, precision, input layout.

One rule for precision everywhere (train, evaluate, ablation, fine-tuning):
``auto`` (the default) is bf16 only where the hardware computes it -- CUDA,
or a CPU with AMX or AVX512-BF16 -- and fp32 elsewhere, where bf16 is
emulated and measured 20-35x slower than fp32 (AMD EPYC Zen 3, AVX2) for no
accuracy gain.  :func:`run_line` is the first line every run logs, so a log
always says which device, precision and threads it ran with.
"""

import contextlib
from typing import Any, ContextManager, Optional

import numpy as np

#: ``--precision`` values; ``auto`` resolves with :func:`resolve_precision`.
PRECISIONS = ('auto', 'bf16', 'fp32')


def resolve_device(name: str = 'auto') -> Any:
    """Return a torch device: CUDA when asked for or available under 'auto', else CPU."""
    import torch
    if name == 'auto':
        name = 'cuda' if torch.cuda.is_available() else 'cpu'
    return torch.device(name)


def native_bf16(device: Any) -> bool:
    """Return whether ``device`` computes bf16 natively (CUDA; AMX / AVX512-BF16 on a CPU)."""
    if device.type != 'cpu':
        return True
    from skobj_ros.backends.cpu import cpu_features
    return bool(cpu_features()['native_bf16'])


def resolve_precision(device: Any, precision: str) -> str:
    """
    Return 'bf16' or 'fp32' for ``precision`` on ``device``.

    'auto' is bf16 only where the hardware computes it natively (CUDA, or a CPU
    with AMX / AVX512-BF16): elsewhere bf16 is emulated and many times
    slower than fp32, for no accuracy gain.
    """
    if precision not in PRECISIONS:
        raise ValueError(f'precision must be one of {PRECISIONS}, got {precision!r}')
    if precision != 'auto':
        return precision
    return 'bf16' if native_bf16(device) else 'fp32'


def precision_text(device: Any, precision: str) -> str:
    """Return the precision a run uses in words: ``fp32 (auto: no native bf16 on this CPU)``."""
    resolved = resolve_precision(device, precision)
    if precision == 'auto':
        why = 'native bf16' if resolved == 'bf16' else f'no native bf16 on this {device.type}'
        return f'{resolved} (auto: {why})'
    if resolved == 'bf16' and not native_bf16(device):
        return 'bf16 (EMULATED on this CPU: many times slower than fp32; --precision auto)'
    return resolved


def run_line(command: str, device: Any, precision: str, world_size: int = 1,
             workers: int = 0) -> str:
    """Return a run's first log line: device, precision, threads, processes, workers."""
    import torch
    where = str(device)
    if device.type == 'cuda':
        where += f' ({torch.cuda.get_device_name(device)})'
    return (f'{command}: device {where}, precision {precision_text(device, precision)}, '
            f'{torch.get_num_threads()} threads, world size {world_size}, '
            f'{workers} loader workers')


def autocast(device: Any, precision: str) -> ContextManager:
    """Return the autocast context of ``precision`` ('auto', 'bf16' or 'fp32') on ``device``."""
    import torch
    if resolve_precision(device, precision) == 'fp32':
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def memory_format(meta_or_ndim: Any) -> Any:
    """Return the channels-last format of a model's input: 3d for PC3D, 2d for the 2D-CNN."""
    import torch
    ndim = meta_or_ndim if isinstance(meta_or_ndim, int) else \
        meta_or_ndim.family.window_ndim + 1
    return torch.channels_last if ndim == 4 else torch.channels_last_3d


def to_input(batch: Any, device: Any, non_blocking: bool = False) -> Any:
    """
    Move a ``[N, C, T, H, W]`` (2D-CNN ``[N, 3, H, W]``) batch to ``device``, channels-last.

    ``batch`` is a numpy array or a (possibly pinned) CPU tensor;
    ``non_blocking`` overlaps the copy of a pinned batch with the GPU's work.
    """
    import torch
    x = batch if torch.is_tensor(batch) else torch.from_numpy(np.ascontiguousarray(batch))
    x = x.to(device, non_blocking=non_blocking)
    return x.contiguous(memory_format=memory_format(x.dim()))


def optional_threads(threads: Optional[int], device: Any) -> None:
    """Set torch's CPU threads for a run on ``device`` (at least 1; CUDA runs keep torch's)."""
    import torch
    if device.type == 'cpu' and threads:
        torch.set_num_threads(max(1, int(threads)))
