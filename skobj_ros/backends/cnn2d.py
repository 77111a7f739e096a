"""
Inference backends of the 2D-CNN: ``backend(image [3, H, W]) -> probabilities``.

The same names and interface as PC3D's backends (``eager``, ``fp32``,
``bf16``, ``auto``), on one skeleton image instead of a heatmap volume.
These are the engine classes; which of them a 2D-CNN gets, in which order,
is the family's (:mod:`skobj_ros.families.cnn2d`), and the one engine loop
that builds them is :func:`skobj_ros.backends.make_backend`:

``eager``
    The ResNet-50 module as written, fp32: the numerical reference.
``fp32``
    BatchNorm folded into the convolutions (in float64, the PC3D backends'
    :func:`~skobj_ros.backends.fold.fold_conv_bn`), weights reordered once
    into oneDNN's blocked layout for the image size, every convolution a
    oneDNN call with fused bias + ReLU and the residual add + ReLU fused
    into each block's last convolution, on channels-last activations.
    Equal to eager to ~1e-7 (summation order only).
``bf16``
    The same plan in bfloat16 where the CPU has it natively (AMX or
    AVX512-BF16); refused elsewhere, where oneDNN only emulates it.
``auto``
    bf16 where native, else fp32; a candidate that fails to build or to run
    its first image passes to the next (-> the folded channels-last module
    in eager PyTorch -> eager).
"""

import copy
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from skobj_ros.backends.base import (Backend, BackendUnavailable, ConvSpec, EagerBackend,
                                     onednn_precision, precision_of, Shape)
from skobj_ros.backends.fold import fold_conv_bn
from skobj_ros.networks.cnn2d import Bottleneck, CNN2D
import torch
from torch import nn
import torch.nn.functional as F

_CL = torch.channels_last


class _ImageInput:
    """Shape checks for one skeleton image ``[3, H, W]`` (PC3D's backends take 4-D windows)."""

    input_ndim = 3


class EagerCNN2D(_ImageInput, EagerBackend):
    """Plain PyTorch fp32 forward of the 2D-CNN, the numerical reference."""


def _is_bn(module: Any) -> bool:
    return isinstance(module, nn.BatchNorm2d) and module.track_running_stats


def _is_conv(module: Any) -> bool:
    return (isinstance(module, nn.Conv2d) and module.groups == 1
            and module.padding_mode == 'zeros' and isinstance(module.padding, tuple))


def plan_of(model: nn.Module) -> Dict[str, Any]:
    """
    Describe the 2D-CNN as folded convolutions; raise BackendUnavailable if it is not one.

    The fast engines re-implement the forward from this plan, so every
    structural assumption (stem + ReLU + max pool, bottlenecks whose last BN
    has no ReLU before the add, average pool + linear head) is checked.
    """
    if not isinstance(model, CNN2D):
        raise BackendUnavailable(f'not a 2D-CNN network ({type(model).__name__})')
    blocks = [blk for name in model.res_layers for blk in getattr(model, name)]
    pool = model.maxpool
    ok = (_is_conv(model.conv1) and _is_bn(model.bn1) and isinstance(pool, nn.MaxPool2d)
          and not pool.ceil_mode and pool.dilation in (1, (1, 1)) and not pool.return_indices
          and isinstance(model.fc, nn.Linear) and isinstance(model.avgpool, nn.AdaptiveAvgPool2d)
          and model.avgpool.output_size in (1, (1, 1)))
    for blk in blocks:
        ok = ok and isinstance(blk, Bottleneck) and all(
            _is_conv(getattr(blk, f'conv{i}')) and _is_bn(getattr(blk, f'bn{i}'))
            for i in (1, 2, 3))
        ds = blk.downsample
        ok = ok and (ds is None or (isinstance(ds, nn.Sequential) and len(ds) == 2
                                    and _is_conv(ds[0]) and _is_bn(ds[1])))
    if not ok:
        raise BackendUnavailable('2D-CNN structure differs from what the fused plan implements')

    def conv(c: nn.Conv2d, bn: nn.Module) -> ConvSpec:
        weight, bias = fold_conv_bn(c, bn)
        return {'weight': weight, 'bias': bias, 'padding': list(c.padding),
                'stride': list(c.stride), 'dilation': list(c.dilation)}
    return {
        'stem': conv(model.conv1, model.bn1),
        'pool': {'kernel_size': pool.kernel_size, 'stride': pool.stride, 'padding': pool.padding},
        'blocks': [{'conv1': conv(b.conv1, b.bn1), 'conv2': conv(b.conv2, b.bn2),
                    'conv3': conv(b.conv3, b.bn3),
                    'downsample': conv(*b.downsample) if b.downsample is not None else None}
                   for b in blocks],
        'fc_weight': model.fc.weight.detach().float().clone(),
        'fc_bias': model.fc.bias.detach().float().clone(),
    }


def _out_size(size: Sequence[int], spec: ConvSpec) -> List[int]:
    """Return ``[N, C_out, H', W']`` of a conv spec applied to ``size``."""
    kernel = spec['weight'].shape[2:]
    spatial = [(size[2 + i] + 2 * spec['padding'][i] - spec['dilation'][i] * (kernel[i] - 1)
                - 1) // spec['stride'][i] + 1 for i in range(2)]
    return [size[0], spec['weight'].shape[0]] + spatial


def _pool_size(size: List[int], pool: Dict[str, Any]) -> List[int]:
    def one(n: int, i: int) -> int:
        k = pool['kernel_size'] if np.ndim(pool['kernel_size']) == 0 else pool['kernel_size'][i]
        s = pool['stride'] if np.ndim(pool['stride']) == 0 else pool['stride'][i]
        p = pool['padding'] if np.ndim(pool['padding']) == 0 else pool['padding'][i]
        return (n + 2 * p - k) // s + 1
    return size[:2] + [one(size[2], 0), one(size[3], 1)]


class OneDNNCNN2D(_ImageInput, Backend):
    """
    The plan as oneDNN fused 2D convolutions with weights packed for the image size.

    ``torch.ops.mkldnn._convolution_pointwise`` is what inductor emits for
    frozen convolutions, so this runs at inductor's speed with no compiler
    and no start-up beyond packing the weights (well under a second).
    """

    engine = 'onednn'

    def __init__(self, model: nn.Module, dtype: torch.dtype = torch.float32,
                 input_shape: Optional[Sequence[int]] = None) -> None:
        self.name, self.tolerance = onednn_precision(dtype)
        self.dtype = dtype
        self.plan = plan_of(model)
        self._packed: Dict[Shape, Any] = {}
        super().__init__(model, input_shape)

    def _pack(self, spec: ConvSpec, size: List[int]) -> Tuple[Tuple[Any, ...], List[int]]:
        weight = spec['weight'].to(self.dtype).contiguous(memory_format=_CL)
        args = (spec['padding'], spec['stride'], spec['dilation'], 1)
        packed = torch.ops.mkldnn._reorder_convolution_weight(weight, *args, list(size))
        return (packed, spec['bias'].to(self.dtype)) + args, _out_size(size, spec)

    def _prepare(self, shape: Shape) -> None:
        size = [1] + list(shape)
        stem, size = self._pack(self.plan['stem'], size)
        size = _pool_size(size, self.plan['pool'])
        self._packed[shape] = (stem, self._pack_blocks(self.plan['blocks'], size)[0])

    def _logits(self, x: torch.Tensor) -> torch.Tensor:
        conv = torch.ops.mkldnn._convolution_pointwise
        conv_add_relu = torch.ops.mkldnn._convolution_pointwise_.binary
        stem, blocks = self._packed[tuple(x.shape[1:])]
        pool = self.plan['pool']
        x = x.to(self.dtype).contiguous(memory_format=_CL)
        x = conv(x, *stem, 'relu', [], '')
        x = F.max_pool2d(x, pool['kernel_size'], pool['stride'], pool['padding'])
        for c1, c2, c3, ds in blocks:
            identity = x if ds is None else conv(x, *ds, 'none', [], '')
            y = conv(x, *c1, 'relu', [], '')
            y = conv(y, *c2, 'relu', [], '')
            # identity = relu(identity + conv3(y)) in place: identity is this backend's own
            # tensor (the pool output, a projection or a block output), never the caller's.
            x = conv_add_relu(identity, y, *c3, 'add', 1.0, 'relu', [], '')
        features = x.float().mean(dim=(2, 3))
        return F.linear(features, self.plan['fc_weight'], self.plan['fc_bias'])


def folded_module(model: nn.Module) -> nn.Module:
    """Return a copy of the 2D-CNN with BatchNorm folded into its convolutions, channels-last."""
    plan_of(model)  # refuse models the folding below would get wrong
    folded: Any = copy.deepcopy(model).eval()  # a CNN2D (plan_of checked): read by name

    def fold(conv: Any, bn: nn.Module) -> nn.Conv2d:
        weight, bias = fold_conv_bn(conv, bn)
        new = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride,
                        conv.padding, conv.dilation, bias=True)
        with torch.no_grad():
            new.weight.copy_(weight)
            new.get_parameter('bias').copy_(bias)
        return new
    folded.conv1, folded.bn1 = fold(folded.conv1, folded.bn1), nn.Identity()
    for name in folded.res_layers:
        for blk in getattr(folded, name):
            for i in (1, 2, 3):
                setattr(blk, f'conv{i}', fold(getattr(blk, f'conv{i}'), getattr(blk, f'bn{i}')))
                setattr(blk, f'bn{i}', nn.Identity())
            if blk.downsample is not None:
                blk.downsample = nn.Sequential(fold(*blk.downsample), nn.Identity())
    return folded.to(memory_format=_CL)


class ChannelsLastCNN2D(_ImageInput, Backend):
    """The folded 2D-CNN in eager PyTorch on channels-last tensors (stock ops only)."""

    engine = 'channels_last'

    def __init__(self, model: nn.Module, dtype: torch.dtype = torch.float32,
                 input_shape: Optional[Sequence[int]] = None) -> None:
        self.dtype = dtype
        self.name, self.tolerance = precision_of(dtype)
        folded = folded_module(model)
        self.fc = folded.get_submodule('fc').float()
        folded.fc = nn.Identity()
        self.body = folded.to(dtype)
        super().__init__(model, input_shape)

    def _logits(self, x: torch.Tensor) -> torch.Tensor:
        features = self.body(x.to(self.dtype).contiguous(memory_format=_CL))
        return self.fc(features.float())
