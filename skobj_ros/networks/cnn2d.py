"""
2D-CNN: the ResNet-50 that classifies VA-CNN's skeleton images (the paper's second model).

VA-CNN turns a whole action into one small RGB image (one column per frame,
one row per joint or object class, see
:mod:`skobj_ros.encoding.skeleton_image`) and classifies it with an ordinary
image ResNet-50; the paper drops VA-CNN's view-adaptation module and calls
the rest 2D-CNN.  This is that network: the standard ImageNet stem (7x7
stride-2 convolution, BatchNorm, ReLU, 3x3 stride-2 max pool), four stages of
bottleneck blocks (3, 4, 6 and 3 blocks, the stride on the 3x3 convolution as
in torchvision's "ResNet v1.5"), global average pooling and a linear layer.

Submodule names follow torchvision's ``resnet50`` (``conv1``, ``bn1``,
``layer3.2.conv2``, ``layer2.0.downsample.0``, ``fc``), so a torchvision
state dict of the same width loads one to one.  ``base_channels`` scales the
width (64 is ResNet-50 itself; 16 is the CPU-sized default model).  No
pretrained weights can be downloaded on these machines: models here are
trained from scratch.
"""

from typing import List, Optional, Sequence

import torch
from torch import nn

#: ResNet-50's blocks per stage.
STAGE_BLOCKS = (3, 4, 6, 3)
#: ResNet-50's stem width; stage ``i`` has ``base_channels * 2**i`` bottleneck planes.
BASE_CHANNELS = 64
EXPANSION = 4


def conv3x3(in_channels: int, out_channels: int, stride: int = 1) -> nn.Conv2d:
    """Return a 3x3 convolution with padding 1 and no bias (BatchNorm follows)."""
    return nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)


def conv1x1(in_channels: int, out_channels: int, stride: int = 1) -> nn.Conv2d:
    """Return a 1x1 convolution without bias (BatchNorm follows)."""
    return nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False)


class Bottleneck(nn.Module):
    """
    1x1 reduce, 3x3 (carrying the stride), 1x1 expand, each with BatchNorm; residual add.

    The stride sits on the 3x3 convolution (torchvision's layout), which
    keeps more of the input than striding the first 1x1 does.
    """

    def __init__(self, in_channels: int, planes: int, stride: int = 1,
                 downsample: Optional[nn.Module] = None) -> None:
        super().__init__()
        self.conv1 = conv1x1(in_channels, planes)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = conv3x3(planes, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = conv1x1(planes, planes * EXPANSION)
        self.bn3 = nn.BatchNorm2d(planes * EXPANSION)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Residual branch plus (projected) identity, then ReLU."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


class CNN2D(nn.Module):
    """
    ResNet-50 image classifier: skeleton image ``[N, 3, H, W]`` to logits ``[N, classes]``.

    ``base_channels`` (64 = ResNet-50) and ``stage_blocks`` shrink the
    network for the CPU and for tests.  ``in_channels`` is the number of
    image channels (3: R = x, G = y, B = 0, as VA-CNN feeds them).
    """

    def __init__(self, num_classes: int, in_channels: int = 3,
                 base_channels: int = BASE_CHANNELS, stage_blocks: Sequence[int] = STAGE_BLOCKS,
                 zero_init_residual: bool = True) -> None:
        super().__init__()
        self.num_classes = int(num_classes)
        self.in_channels = int(in_channels)
        self.base_channels = int(base_channels)
        self.stage_blocks = tuple(int(b) for b in stage_blocks)
        if len(self.stage_blocks) != len(STAGE_BLOCKS):
            raise ValueError(f'stage_blocks must have {len(STAGE_BLOCKS)} entries, '
                             f'got {self.stage_blocks}')
        width = self.base_channels
        self.conv1 = nn.Conv2d(self.in_channels, width, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        inplanes = width
        self.res_layers: List[str] = []
        for i, blocks in enumerate(self.stage_blocks):
            planes = width * 2 ** i
            name = f'layer{i + 1}'
            self.add_module(name, self._make_layer(inplanes, planes, blocks, 1 if i == 0 else 2))
            self.res_layers.append(name)
            inplanes = planes * EXPANSION
        self.feat_dim = inplanes
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Linear(inplanes, self.num_classes)
        self.init_weights(zero_init_residual)

    @staticmethod
    def _make_layer(inplanes: int, planes: int, blocks: int, stride: int) -> nn.Sequential:
        downsample = None
        if stride != 1 or inplanes != planes * EXPANSION:
            downsample = nn.Sequential(conv1x1(inplanes, planes * EXPANSION, stride),
                                       nn.BatchNorm2d(planes * EXPANSION))
        layers = [Bottleneck(inplanes, planes, stride, downsample)]
        layers += [Bottleneck(planes * EXPANSION, planes) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def init_weights(self, zero_init_residual: bool = True) -> None:
        """
        Initialize for training from scratch (no pretrained weights exist here).

        Kaiming-normal (fan_out, ReLU) convolutions and unit BatchNorm, as
        torchvision; with ``zero_init_residual`` the last BN of every block
        starts at zero so each block starts as the identity, which helps
        a network trained from scratch on a small data set.
        """
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode='fan_out', nonlinearity='relu')
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        if zero_init_residual:
            for m in self.modules():
                if isinstance(m, Bottleneck):
                    nn.init.zeros_(m.bn3.weight)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Return the last stage's feature map ``[N, feat_dim, H/32, W/32]``."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        for name in self.res_layers:
            x = getattr(self, name)(x)
        return x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Classify a batch of skeleton images."""
        return self.fc(self.avgpool(self.features(x)).flatten(1))
