"""
The fallback engines: folded BN in eager PyTorch (channels-last), and ``torch.compile``.

Why not ``torch.compile`` by default (``engine='compile'``, kept for the
benchmark): with inductor, freezing and channels-last it runs at the same
speed (its frozen graph is the same oneDNN calls), but it needs a C++
compiler and 10-30 s per start even with its persistent cache (the FX
graph cache is bypassed for frozen graphs holding oneDNN weights), and its
guards depend on thread-local modes. The oneDNN plan builds in well under a
second with no compiler and no cache. ``channels_last`` (folded BN, eager
PyTorch) is the fallback that needs only stock ops.
"""

import copy
import os
import shutil
from typing import Optional, Sequence

from skobj_ros.backends.base import Backend, BackendUnavailable, CHANNELS_LAST, precision_of
from skobj_ros.backends.fold import folded_module
import torch
from torch import nn


class ChannelsLastBackend(Backend):
    """
    The folded model in eager PyTorch on channels-last-3d tensors.

    Needs nothing beyond stock torch ops, so it is the fast engines'
    fallback; about 1.5x eager in fp32, 3x in bf16.
    """

    engine = 'channels_last'
    batched = True

    def __init__(self, model: nn.Module, dtype: torch.dtype = torch.float32,
                 input_shape: Optional[Sequence[int]] = None) -> None:
        self.dtype = dtype
        self.name, self.tolerance = precision_of(dtype)
        folded = folded_module(model)
        self.backbone = folded.get_submodule('backbone').to(dtype)
        self.fc = folded.get_submodule('cls_head.fc_cls').float()
        super().__init__(model, input_shape)

    def _logits(self, x: torch.Tensor) -> torch.Tensor:
        x = self.backbone(x.to(self.dtype, memory_format=CHANNELS_LAST))
        return self.fc(x.float().mean(dim=(2, 3, 4)))


def default_cache_dir() -> str:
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

    def __init__(self, model: nn.Module, dtype: torch.dtype = torch.float32,
                 input_shape: Optional[Sequence[int]] = None,
                 cache_dir: Optional[str] = None) -> None:
        if not (shutil.which(os.environ.get('CXX', 'g++')) or shutil.which('c++')):
            raise BackendUnavailable('torch.compile needs a C++ compiler (none found)')
        os.environ.setdefault('TORCHINDUCTOR_CACHE_DIR', cache_dir or default_cache_dir())
        # Inductor's config loads the compiler stack (seconds): only for this engine.
        import torch._inductor.config as inductor_config
        inductor_config.freezing = True
        inductor_config.fx_graph_cache = True
        self.dtype = dtype
        self.name, self.tolerance = precision_of(dtype)
        # torch documents and runs Module.to(memory_format=...); its stubs omit the overload.
        net = copy.deepcopy(model).eval()
        net = net.to(memory_format=CHANNELS_LAST)  # type: ignore[call-overload]
        self._compiled = torch.compile(net, backend='inductor', dynamic=False)
        super().__init__(model, input_shape)

    def _logits(self, x: torch.Tensor) -> torch.Tensor:
        x = x.contiguous(memory_format=CHANNELS_LAST)
        if self.dtype == torch.bfloat16:
            with torch.autocast('cpu', dtype=torch.bfloat16):
                return self._compiled(x).float()
        return self._compiled(x)
