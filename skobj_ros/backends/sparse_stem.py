"""
PC3D's stem (convolution, bias, ReLU, max pool) computed from the nonzero inputs only.

A PoseConv3D window is a stack of small Gaussian heatmaps: about 0.5 % of
its values are nonzero (1.2 % at most in the synthetic test set), while the
stem, a 1 x 7 x 7 convolution at full resolution, is a third of the
network's multiply-adds. The kernel (the C extension ``skobj_ros._stem``,
built by ``setup.py``) scatters each nonzero value times the flipped
kernel into a per-frame accumulator, then pools, adds the bias and applies
the ReLU while the accumulator is in the cache: about 1/100 of the dense
work, the same sums in another order (fp32 results equal to ~1e-6).

The fast backends use it through :class:`SparseStem` wherever it fits:
per chunk of frames they count the nonzeros and fall back to the dense
oneDNN stem above :data:`MAX_DENSITY`, so a dense input costs a count and
is never slower than before. The extension is optional: built without a C
compiler it is missing, :data:`UNAVAILABLE` says why, and the dense stem
runs.
"""

from typing import Any, Dict, Optional

import torch

try:  # optional: the C extension, built only where setup.py found a compiler
    import skobj_ros.backends._stem as _stem
    UNAVAILABLE = None
except ImportError as exc:  # built without a compiler, or an old build
    _stem = None
    UNAVAILABLE = f'the sparse stem kernel skobj_ros._stem is not built ({exc})'

#: Fraction of nonzero input values above which the dense stem is faster. Measured per
#: 48 x 56 x 56 window (2 threads, uniformly scattered nonzeros, the worst case): the
#: kernel takes 6 ms at 0.5 %, 20 ms at 8 %, 31 ms at 12 %; the dense stem + pool +
#: layout copy 45-66 ms in fp32 and 13-14 ms in bf16 (where the kernel takes 14 ms at 4 %).
MAX_DENSITY = {torch.float32: 0.12, torch.bfloat16: 0.03}

_OUT_DTYPES = (torch.float32, torch.bfloat16)


def unfit(stem: Dict[str, Any], pool: Dict[str, Any]) -> Optional[str]:
    """
    Return why the sparse kernel cannot compute this stem and pool, or None if it can.

    ``stem`` and ``pool`` are the fused plan's entries (see
    :func:`skobj_ros.backends.fold.plan_of`): a 1 x KH x KW convolution with
    stride 1, no dilation and "same" padding (odd KH, KW) followed by a
    ReLU (the plan checks it), and a 1 x PH x PW max pool with stride 1
    and "same" padding.
    """
    if _stem is None:
        return UNAVAILABLE
    weight = stem['weight']
    kt, kh, kw = weight.shape[2:]
    if not (kt == 1 and kh % 2 and kw % 2 and list(stem['stride']) == [1, 1, 1]
            and list(stem['dilation']) == [1, 1, 1]
            and list(stem['padding']) == [0, kh // 2, kw // 2]):
        return (f'stem conv {tuple(weight.shape[2:])} stride {stem["stride"]} padding '
                f'{stem["padding"]} is not a 1 x k x k "same" convolution')
    pt, ph, pw = pool['kernel_size']
    if not (pt == 1 and ph % 2 and pw % 2 and tuple(pool['stride']) == (1, 1, 1)
            and tuple(pool['padding']) == (0, ph // 2, pw // 2)):
        return f'stem pool {pool} is not a 1 x k x k stride-1 "same" max pool'
    if weight.shape[0] > 4096:
        return f'stem has {weight.shape[0]} output channels (at most 4096)'
    return None


class SparseStem:
    """
    One folded stem + pool, ready for the sparse kernel; ``out`` dtype float32 or bfloat16.

    The kernel accumulates in fp32 whatever ``dtype`` is (bf16 is only the
    stored result, rounded to nearest even like torch's conversion).
    """

    def __init__(self, stem: Dict[str, Any], pool: Dict[str, Any],
                 dtype: torch.dtype = torch.float32, max_density: Optional[float] = None) -> None:
        reason = unfit(stem, pool)
        if reason is not None:
            raise ValueError(reason)
        if dtype not in _OUT_DTYPES:
            raise ValueError(f'sparse stem output dtype {dtype} (float32 or bfloat16)')
        weight = stem['weight'][:, :, 0]  # O, C, KH, KW
        self.out_channels, self.in_channels, self.kh, self.kw = weight.shape
        self.ph, self.pw = pool['kernel_size'][1:]
        # [C, KH, KW, O], flipped: input (y, x) adds w[c, i, j] to accumulator (y + i, x + j).
        self.weight = weight.flip(2, 3).permute(1, 2, 3, 0).float().contiguous()
        self.bias = stem['bias'].float().contiguous()
        self.dtype = dtype
        self.max_density = MAX_DENSITY[dtype] if max_density is None else float(max_density)

    def _checked(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 5 and x.shape[0] == 1:
            x = x[0]
        if not (x.dim() == 4 and x.dtype == torch.float32 and x.is_contiguous()
                and x.device.type == 'cpu'):
            raise ValueError(f'sparse stem needs a contiguous float32 CPU window [C, T, H, W], '
                             f'got {x.dtype} {tuple(x.shape)} on {x.device}')
        if x.shape[0] != self.in_channels:
            raise ValueError(f'window has {x.shape[0]} channels, the stem takes '
                             f'{self.in_channels}')
        return x

    def count_nonzero(self, x: torch.Tensor, t0: int, t1: int) -> int:
        """Return the number of nonzero values of frames ``[t0, t1)`` of ``x``."""
        x = self._checked(x)
        return _stem.count_nonzero(x.data_ptr(), *x.shape, int(t0), int(t1))

    def worth_it(self, x: torch.Tensor, t0: int, t1: int) -> bool:
        """Return whether frames ``[t0, t1)`` of ``x`` are sparse enough for the kernel."""
        x = self._checked(x)
        size = x.shape[0] * (t1 - t0) * x.shape[2] * x.shape[3]
        count = _stem.count_nonzero(x.data_ptr(), *x.shape, int(t0), int(t1))
        return count <= self.max_density * size

    def new_out(self, frames: int, height: int, width: int) -> torch.Tensor:
        """Return an output buffer for :meth:`__call__` (``[frames, H, W, O]``)."""
        return torch.empty((frames, height, width, self.out_channels), dtype=self.dtype)

    def __call__(self, x: torch.Tensor, t0: int, t1: int, out: Optional[torch.Tensor] = None,
                 threads: Optional[int] = None) -> torch.Tensor:
        """
        Return pool(relu(conv(x) + bias)) of frames ``[t0, t1)`` as ``[1, O, t, H, W]``.

        The result is a channels-last-3d view of ``out`` (``[t, H, W, O]``,
        made if not given), the layout the oneDNN blocks take. ``threads``
        defaults to torch's intra-op thread count.
        """
        x = self._checked(x)
        _, frames, height, width = x.shape
        t0, t1 = int(t0), int(t1)
        if not 0 <= t0 < t1 <= frames:
            raise ValueError(f'frames [{t0}, {t1}) outside a {frames}-frame window')
        shape = (t1 - t0, height, width, self.out_channels)
        if out is None:
            out = self.new_out(*shape[:3])
        elif not (tuple(out.shape) == shape and out.dtype == self.dtype and out.is_contiguous()):
            raise ValueError(f'out must be a contiguous {self.dtype} tensor of shape {shape}, '
                             f'got {out.dtype} {tuple(out.shape)}')
        threads = torch.get_num_threads() if threads is None else int(threads)
        _stem.stem_pool(x.data_ptr(), *x.shape, t0, t1, self.weight.data_ptr(), self.kh,
                        self.kw, self.out_channels, self.bias.data_ptr(), self.ph, self.pw,
                        out.data_ptr(), self.dtype == torch.bfloat16, max(1, threads))
        return out.permute(3, 0, 1, 2)[None]
