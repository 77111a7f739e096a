"""
PC3D: the SlowOnly-R50 3D CNN that PoseConv3D uses on keypoint heatmaps.

The network follows PYSKL's ``ResNet3dSlowOnly`` with the keypoint settings of
``configs/posec3d/slowonly_r50_*/joint.py`` plus an ``I3DHead``: a 1x7x7 stem
at full resolution, three bottleneck stages (4, 6 and 3 blocks) whose last two
use 3x1x1 temporal kernels, global average pooling, dropout and a linear layer.
Submodule names mirror PYSKL's (``backbone.layer2.0.conv1.conv.weight``,
``cls_head.fc_cls.weight``, ...) so weights trained there map one to one.

Like PYSKL (and MMAction2), the stem is followed by a 3x3 max pool of stride 1:
it keeps the resolution but is a max filter, so it is part of the function a
trained checkpoint computes.
"""

from typing import List, Optional, Sequence, Tuple, Union

import torch
from torch import nn

#: A 3D convolution's kernel, stride or padding: one int for all three axes, or (T, H, W).
Size3 = Union[int, Tuple[int, int, int]]

#: Per-stage settings of the PoseConv3D keypoint backbone (three stages).
SPATIAL_STRIDES = (2, 2, 2)
TEMPORAL_STRIDES = (1, 1, 2)
STAGE_INFLATE = (False, True, True)
EXPANSION = 4


class ConvBN(nn.Module):
    """
    Conv3d without bias, BatchNorm3d and an optional ReLU.

    A module of its own (``.conv``, ``.bn``) so state-dict keys match PYSKL's
    ``ConvModule``.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: Size3,
                 stride: Size3 = 1, padding: Size3 = 0, relu: bool = True) -> None:
        super().__init__()
        self.conv = nn.Conv3d(in_channels, out_channels, kernel_size, stride=stride,
                              padding=padding, bias=False)
        self.bn = nn.BatchNorm3d(out_channels)
        self.relu = nn.ReLU(inplace=True) if relu else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Apply conv, norm and (if any) activation."""
        x = self.bn(self.conv(x))
        if self.relu is not None:
            x = self.relu(x)
        return x


class Bottleneck3d(nn.Module):
    """
    ResNet bottleneck, 'pytorch' style: the stride sits on the 3x3 conv.

    Inflated blocks give their first 1x1 conv a 3x1x1 temporal kernel, which is
    the only place SlowOnly mixes information over time.
    """

    def __init__(self, in_channels: int, planes: int, spatial_stride: int = 1,
                 temporal_stride: int = 1, inflate: bool = False,
                 downsample: Optional[nn.Module] = None) -> None:
        super().__init__()
        if inflate:
            self.conv1 = ConvBN(in_channels, planes, (3, 1, 1), padding=(1, 0, 0))
        else:
            self.conv1 = ConvBN(in_channels, planes, 1)
        self.conv2 = ConvBN(planes, planes, (1, 3, 3),
                            stride=(temporal_stride, spatial_stride, spatial_stride),
                            padding=(0, 1, 1))
        self.conv3 = ConvBN(planes, planes * EXPANSION, 1, relu=False)
        self.downsample = downsample
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Residual branch plus (projected) identity, then ReLU."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.conv3(self.conv2(self.conv1(x)))
        return self.relu(out + identity)


class SlowOnlyBackbone(nn.Module):
    """ResNet3dSlowOnly with the PoseConv3D keypoint configuration."""

    def __init__(self, in_channels: int, base_channels: int = 32,
                 stage_blocks: Sequence[int] = (4, 6, 3)) -> None:
        super().__init__()
        if len(stage_blocks) != len(SPATIAL_STRIDES):
            raise ValueError(f'stage_blocks must have {len(SPATIAL_STRIDES)} entries, '
                             f'got {tuple(stage_blocks)}')
        self.conv1 = ConvBN(in_channels, base_channels, (1, 7, 7), padding=(0, 3, 3))
        self.maxpool = nn.MaxPool3d(kernel_size=(1, 3, 3), stride=1, padding=(0, 1, 1))
        inplanes = base_channels
        self.res_layers: List[str] = []
        for i, num_blocks in enumerate(stage_blocks):
            planes = base_channels * 2 ** i
            layer = self._make_layer(inplanes, planes, num_blocks, SPATIAL_STRIDES[i],
                                     TEMPORAL_STRIDES[i], STAGE_INFLATE[i])
            name = f'layer{i + 1}'
            self.add_module(name, layer)
            self.res_layers.append(name)
            inplanes = planes * EXPANSION
        self.feat_dim = inplanes

    @staticmethod
    def _make_layer(inplanes: int, planes: int, num_blocks: int, spatial_stride: int,
                    temporal_stride: int, inflate: bool) -> nn.Sequential:
        downsample = None
        if spatial_stride != 1 or inplanes != planes * EXPANSION:
            downsample = ConvBN(inplanes, planes * EXPANSION, 1,
                                stride=(temporal_stride, spatial_stride, spatial_stride),
                                relu=False)
        blocks = [Bottleneck3d(inplanes, planes, spatial_stride, temporal_stride, inflate,
                               downsample)]
        blocks += [Bottleneck3d(planes * EXPANSION, planes, inflate=inflate)
                   for _ in range(1, num_blocks)]
        return nn.Sequential(*blocks)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Return the last stage's feature map ``[N, feat_dim, T', H', W']``."""
        x = self.maxpool(self.conv1(x))
        for name in self.res_layers:
            x = getattr(self, name)(x)
        return x


class I3DHead(nn.Module):
    """Global average pool, dropout and a linear classifier."""

    def __init__(self, in_channels: int, num_classes: int, dropout: float = 0.5) -> None:
        super().__init__()
        self.dropout = nn.Dropout(p=dropout) if dropout > 0 else None
        self.fc_cls = nn.Linear(in_channels, num_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Pool over time and space (any memory format) and classify."""
        x = x.mean(dim=(2, 3, 4))
        if self.dropout is not None:
            x = self.dropout(x)
        return self.fc_cls(x)


class PC3D(nn.Module):
    """
    PoseConv3D classifier: heatmap clip ``[N, C, T, H, W]`` to logits ``[N, classes]``.

    ``base_channels`` and ``stage_blocks`` shrink the network for tests and
    fast experiments; the defaults are the paper's SlowOnly-R50.
    """

    def __init__(self, in_channels: int, num_classes: int, base_channels: int = 32,
                 stage_blocks: Sequence[int] = (4, 6, 3), dropout: float = 0.5) -> None:
        super().__init__()
        self.in_channels = int(in_channels)
        self.num_classes = int(num_classes)
        self.base_channels = int(base_channels)
        self.stage_blocks = tuple(int(b) for b in stage_blocks)
        self.backbone = SlowOnlyBackbone(self.in_channels, self.base_channels,
                                         self.stage_blocks)
        self.cls_head = I3DHead(self.backbone.feat_dim, self.num_classes, dropout)
        self.init_weights()

    def init_weights(self) -> None:
        """
        Initialize like PYSKL so training from scratch starts where it does.

        Kaiming-normal (fan_out, ReLU) convolutions, unit BatchNorm, the last BN
        of every residual branch zeroed (``zero_init_residual``) so each block
        starts as the identity, and a N(0, 0.01) classifier.
        """
        for m in self.modules():
            if isinstance(m, nn.Conv3d):
                nn.init.kaiming_normal_(m.weight, mode='fan_out', nonlinearity='relu')
            elif isinstance(m, nn.BatchNorm3d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        for m in self.modules():
            if isinstance(m, Bottleneck3d):
                nn.init.zeros_(m.conv3.bn.weight)
        nn.init.normal_(self.cls_head.fc_cls.weight, std=0.01)
        nn.init.zeros_(self.cls_head.fc_cls.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Classify a batch of heatmap clips."""
        return self.cls_head(self.backbone(x))


def count_parameters(model: nn.Module) -> int:
    """Return the number of parameters (trainable or not) of a module."""
    return sum(p.numel() for p in model.parameters())
