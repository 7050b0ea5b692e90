"""ResNet in plain torch with torchvision's exact module and parameter names (He et al., 2016)."""

# Written here because torchvision cannot be imported on the target machines; the names match
# `torchvision.models.resnet` (v1.5: stride on the 3×3 convolution) so a torchvision `resnet50`
# state dict, or VANP's `visual_encoder`, loads with `strict=True`. `width` scales every stage (64 =
# torchvision); `num_classes=None` drops `fc` as VANP does (`fc = Identity`).

from __future__ import annotations

from typing import ClassVar

import torch
from torch import nn

from vilam_viz.errors import ModelError

# depth -> (block name, blocks per stage), as in torchvision's resnet18 ... resnet152
RESNET_LAYERS: dict[int, tuple[str, tuple[int, int, int, int]]] = {
    18: ("basic", (2, 2, 2, 2)),
    34: ("basic", (3, 4, 6, 3)),
    50: ("bottleneck", (3, 4, 6, 3)),
    101: ("bottleneck", (3, 4, 23, 3)),
    152: ("bottleneck", (3, 8, 36, 3)),
}


def conv3x3(in_planes: int, out_planes: int, stride: int = 1) -> nn.Conv2d:
    """3×3 convolution with padding 1 and no bias (torchvision's `conv3x3`)."""
    return nn.Conv2d(in_planes, out_planes, kernel_size=3, stride=stride, padding=1, bias=False)


def conv1x1(in_planes: int, out_planes: int, stride: int = 1) -> nn.Conv2d:
    """1×1 convolution without bias (torchvision's `conv1x1`)."""
    return nn.Conv2d(in_planes, out_planes, kernel_size=1, stride=stride, bias=False)


class BasicBlock(nn.Module):
    """Two 3×3 convolutions with a residual (ResNet-18/34)."""

    expansion: ClassVar[int] = 1

    def __init__(
        self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None
    ) -> None:
        super().__init__()
        self.conv1 = conv3x3(inplanes, planes, stride)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = conv3x3(planes, planes)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample
        self.stride = stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Two 3×3 convolutions plus the (downsampled) identity."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        out += identity
        return self.relu(out)


class Bottleneck(nn.Module):
    """1×1 → 3×3 (strided) → 1×1 with a residual (ResNet-50/101/152).

    One `relu` module is applied three times, as in torchvision, so a forward hook on
    `layer4[-1].relu` (VANP's attention hook) last sees the block's post-residual output.
    """

    expansion: ClassVar[int] = 4

    def __init__(
        self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None
    ) -> None:
        super().__init__()
        self.conv1 = conv1x1(inplanes, planes)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = conv3x3(planes, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = conv1x1(planes, planes * self.expansion)
        self.bn3 = nn.BatchNorm2d(planes * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample
        self.stride = stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """1×1, 3×3, 1×1 convolutions plus the (downsampled) identity."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        out += identity
        return self.relu(out)


class ResNet(nn.Module):
    """torchvision-compatible ResNet; `forward` gives pooled features (or logits with `fc`)."""

    def __init__(
        self,
        depth: int = 50,
        width: int = 64,
        num_classes: int | None = None,
        zero_init_residual: bool = False,
    ) -> None:
        super().__init__()
        if depth not in RESNET_LAYERS:
            raise ModelError(f"unknown ResNet depth {depth}; choose from {sorted(RESNET_LAYERS)}")
        if width < 1:
            raise ModelError(f"ResNet width must be >= 1, got {width}")
        kind, layers = RESNET_LAYERS[depth]
        block: type[BasicBlock] | type[Bottleneck] = BasicBlock if kind == "basic" else Bottleneck
        self.depth = depth
        self.width = width
        self.inplanes = width
        self.conv1 = nn.Conv2d(3, width, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = self._make_layer(block, width, layers[0])
        self.layer2 = self._make_layer(block, width * 2, layers[1], stride=2)
        self.layer3 = self._make_layer(block, width * 4, layers[2], stride=2)
        self.layer4 = self._make_layer(block, width * 8, layers[3], stride=2)
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.out_channels = width * 8 * block.expansion
        self.layer3_channels = width * 4 * block.expansion
        self.fc: nn.Module = (
            nn.Identity() if num_classes is None else nn.Linear(self.out_channels, num_classes)
        )
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.constant_(m.weight, 1.0)
                nn.init.constant_(m.bias, 0.0)
        if zero_init_residual:  # each residual branch starts as zero (Goyal et al.), as VANP sets
            for m in self.modules():
                if isinstance(m, Bottleneck):
                    nn.init.constant_(m.bn3.weight, 0.0)
                elif isinstance(m, BasicBlock):
                    nn.init.constant_(m.bn2.weight, 0.0)

    def _make_layer(
        self,
        block: type[BasicBlock] | type[Bottleneck],
        planes: int,
        blocks: int,
        stride: int = 1,
    ) -> nn.Sequential:
        downsample = None
        if stride != 1 or self.inplanes != planes * block.expansion:
            downsample = nn.Sequential(
                conv1x1(self.inplanes, planes * block.expansion, stride),
                nn.BatchNorm2d(planes * block.expansion),
            )
        modules: list[nn.Module] = [block(self.inplanes, planes, stride, downsample)]
        self.inplanes = planes * block.expansion
        modules.extend(block(self.inplanes, planes) for _ in range(1, blocks))
        return nn.Sequential(*modules)

    def stem(self, x: torch.Tensor) -> torch.Tensor:
        """conv1 → bn1 → relu → maxpool: (B, 3, H, W) -> (B, width, ~H/4, ~W/4)."""
        return self.maxpool(self.relu(self.bn1(self.conv1(x))))

    def forward_features(self, x: torch.Tensor) -> torch.Tensor:
        """The last stage's output (`layer4`): (B, 3, H, W) -> (B, C, ~H/32, ~W/32)."""
        x = self.stem(x)
        x = self.layer1(x)
        x = self.layer2(x)
        x = self.layer3(x)
        return self.layer4(x)

    def forward_layers34(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """`forward_features` that also hands out layer3's output (for a detail head):
        (B, 3, H, W) -> (layer3 (B, C/2, ~H/16, ~W/16), layer4 (B, C, ~H/32, ~W/32))."""
        l3 = self.layer3(self.layer2(self.layer1(self.stem(x))))
        return l3, self.layer4(l3)

    def forward_stages(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Every stage's output by name (stem, layer1..layer4, pool), for layer-by-layer checks."""
        out = {"stem": self.stem(x)}
        prev = out["stem"]
        for name in ("layer1", "layer2", "layer3", "layer4"):
            prev = getattr(self, name)(prev)
            out[name] = prev
        out["pool"] = torch.flatten(self.avgpool(prev), 1)
        return out

    def pool(self, features: torch.Tensor) -> torch.Tensor:
        """Global average pool of `forward_features`: (B, C, h, w) -> (B, C), then `fc`."""
        return self.fc(torch.flatten(self.avgpool(features), 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, C) pooled features (no classifier)."""
        return self.pool(self.forward_features(x))
