"""
PC3D as a plan of BatchNorm-folded convolutions, the input of the fast engines.

The fast engines re-implement the network's forward from :func:`plan_of`,
which checks every structural assumption it makes and refuses
(:class:`~skobj_ros.backends.base.BackendUnavailable`) anything else.
"""

import copy
from typing import Any, Dict, List, Sequence, Tuple, Union

from skobj_ros.backends.base import BackendUnavailable, CHANNELS_LAST, ConvSpec
import torch
from torch import nn


def _fold(convbn: nn.Module) -> Tuple[torch.Tensor, torch.Tensor]:
    """Return (weight, bias) of conv followed by eval BatchNorm, in float64."""
    return fold_conv_bn(convbn.get_submodule('conv'), convbn.get_submodule('bn'))


def _tensor(module: nn.Module, name: str) -> torch.Tensor:
    """Return ``module.<name>``, which folding needs to be a tensor (affine BN, running stats)."""
    value = getattr(module, name, None)
    if not isinstance(value, torch.Tensor):
        raise BackendUnavailable(f'{type(module).__name__}.{name} is {value!r}, not a tensor: '
                                 'folding needs affine BatchNorm with running statistics')
    return value


def fold_conv_bn(conv: nn.Module, bn: nn.Module) -> Tuple[torch.Tensor, torch.Tensor]:
    """Return (weight, bias) of ``conv`` (2D or 3D) followed by eval ``bn``, in float64."""
    eps = float(getattr(bn, 'eps'))
    scale = (_tensor(bn, 'weight').detach().double()
             / torch.sqrt(_tensor(bn, 'running_var').detach().double() + eps))
    conv_weight = _tensor(conv, 'weight')
    weight = conv_weight.detach().double() * scale.view(-1, *[1] * (conv_weight.dim() - 1))
    bias = (_tensor(bn, 'bias').detach().double()
            - _tensor(bn, 'running_mean').detach().double() * scale)
    if getattr(conv, 'bias', None) is not None:
        bias = bias + _tensor(conv, 'bias').detach().double() * scale
    return weight, bias


def _is_convbn(module: Any, relu: bool) -> bool:
    conv = getattr(module, 'conv', None)
    bn = getattr(module, 'bn', None)
    return (isinstance(conv, nn.Conv3d) and isinstance(bn, nn.BatchNorm3d)
            and conv.groups == 1 and conv.padding_mode == 'zeros'
            and isinstance(conv.padding, tuple) and bn.track_running_stats
            and (isinstance(getattr(module, 'relu', None), nn.ReLU) if relu
                 else getattr(module, 'relu', None) is None))


def plan_of(model: nn.Module) -> Dict[str, Any]:
    """
    Describe PC3D as a flat list of folded convolutions; raise BackendUnavailable if not PC3D.

    The fast engines re-implement the network's forward from this plan, so
    the plan checks every structural assumption it makes (stem + max pool,
    bottlenecks whose last conv has no ReLU, mean pool + linear head) rather
    than silently computing something else for a changed model.
    """
    net: Any = model  # any module: this function checks its structure, at run time
    try:
        backbone, head = net.backbone, net.cls_head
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

    def conv(convbn: Any) -> ConvSpec:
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


def _triple(value: Union[int, Sequence[int]]) -> Tuple[int, ...]:
    return (value,) * 3 if isinstance(value, int) else tuple(value)


def conv_out_size(size: Sequence[int], spec: ConvSpec, out_channels: int) -> List[int]:
    kernel = spec['weight'].shape[2:]
    spatial = [(size[2 + i] + 2 * spec['padding'][i] - spec['dilation'][i] * (kernel[i] - 1)
                - 1) // spec['stride'][i] + 1 for i in range(3)]
    return [size[0], out_channels] + spatial


def folded_module(model: nn.Module) -> nn.Module:
    """Return a copy of ``model`` with BatchNorm folded into the convolutions, channels-last."""
    plan_of(model)  # refuse models the folding below would get wrong
    folded = copy.deepcopy(model).eval()
    for module in folded.modules():
        if isinstance(getattr(module, 'bn', None), nn.BatchNorm3d):
            weight, bias = _fold(module)
            old: Any = module.conv  # a Conv3d: plan_of checked every ConvBN
            conv = nn.Conv3d(old.in_channels, old.out_channels, old.kernel_size, old.stride,
                             old.padding, old.dilation, bias=True)
            with torch.no_grad():
                conv.weight.copy_(weight)
                conv.get_parameter('bias').copy_(bias)
            module.conv = conv
            module.bn = nn.Identity()
    # torch documents and runs Module.to(memory_format=...); its stubs omit the overload.
    return folded.to(memory_format=CHANNELS_LAST)  # type: ignore[call-overload]
