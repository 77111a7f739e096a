"""
PC3D as a plan of BatchNorm-folded convolutions, the input of the fast engines.

The fast engines re-implement the network's forward from :func:`plan_of`,
which checks every structural assumption it makes and refuses
(:class:`~skobj_ros.backends.base.BackendUnavailable`) anything else.
"""

import copy

from skobj_ros.backends.base import BackendUnavailable, CHANNELS_LAST
import torch
from torch import nn


def _fold(convbn):
    """Return (weight, bias) of conv followed by eval BatchNorm, in float64."""
    return fold_conv_bn(convbn.conv, convbn.bn)


def fold_conv_bn(conv, bn):
    """Return (weight, bias) of ``conv`` (2D or 3D) followed by eval ``bn``, in float64."""
    scale = bn.weight.detach().double() / torch.sqrt(bn.running_var.detach().double() + bn.eps)
    weight = conv.weight.detach().double() * scale.view(-1, *[1] * (conv.weight.dim() - 1))
    bias = bn.bias.detach().double() - bn.running_mean.detach().double() * scale
    if conv.bias is not None:
        bias = bias + conv.bias.detach().double() * scale
    return weight, bias


def _is_convbn(module, relu):
    conv = getattr(module, 'conv', None)
    bn = getattr(module, 'bn', None)
    return (isinstance(conv, nn.Conv3d) and isinstance(bn, nn.BatchNorm3d)
            and conv.groups == 1 and conv.padding_mode == 'zeros'
            and isinstance(conv.padding, tuple) and bn.track_running_stats
            and (isinstance(getattr(module, 'relu', None), nn.ReLU) if relu
                 else getattr(module, 'relu', None) is None))


def plan_of(model):
    """
    Describe PC3D as a flat list of folded convolutions; raise BackendUnavailable if not PC3D.

    The fast engines re-implement the network's forward from this plan, so
    the plan checks every structural assumption it makes (stem + max pool,
    bottlenecks whose last conv has no ReLU, mean pool + linear head) rather
    than silently computing something else for a changed model.
    """
    try:
        backbone, head = model.backbone, model.cls_head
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

    def conv(convbn):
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


def _triple(value):
    return tuple(value) if isinstance(value, (tuple, list)) else (value,) * 3


def _out_size(size, spec, out_channels):
    kernel = spec['weight'].shape[2:]
    spatial = [(size[2 + i] + 2 * spec['padding'][i] - spec['dilation'][i] * (kernel[i] - 1)
                - 1) // spec['stride'][i] + 1 for i in range(3)]
    return [size[0], out_channels] + spatial


def folded_module(model):
    """Return a copy of ``model`` with BatchNorm folded into the convolutions, channels-last."""
    plan_of(model)  # refuse models the folding below would get wrong
    folded = copy.deepcopy(model).eval()
    for module in folded.modules():
        if isinstance(getattr(module, 'bn', None), nn.BatchNorm3d):
            weight, bias = _fold(module)
            old = module.conv
            conv = nn.Conv3d(old.in_channels, old.out_channels, old.kernel_size, old.stride,
                             old.padding, old.dilation, bias=True)
            with torch.no_grad():
                conv.weight.copy_(weight)
                conv.bias.copy_(bias)
            module.conv = conv
            module.bn = nn.Identity()
    return folded.to(memory_format=CHANNELS_LAST)
