"""ResNet image encoder (He et al. 2016), written here because torchvision does not install
beside torch 2.13. Random initialisation, no ImageNet weights; input in [0, 1], no mean/std
normalisation (as the official CorrI2P code).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["BasicBlock", "ResNetEncoder", "RESNET_LAYERS", "encoder_grid"]

RESNET_LAYERS = {"resnet18": (2, 2, 2, 2), "resnet34": (3, 4, 6, 3)}


def encoder_grid(n: int, stride: int) -> int:
    """Size of the ``stride`` map of an input of size n: each stride-2 layer maps n to
    ``ceil(n / 2)`` (e.g. 80 -> 40, 20, 10, 5, 3)."""
    while stride > 1:
        n, stride = (n + 1) // 2, stride // 2
    return n


class BasicBlock(nn.Module):
    """``relu(bn(conv3x3(relu(bn(conv3x3(x))))) + shortcut(x))``; stride on the first conv."""

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or in_ch != out_ch:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False), nn.BatchNorm2d(out_ch)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + self.shortcut(x))


class ResNetEncoder(nn.Module):
    """ResNet trunk returning the multi-scale maps the CorrI2P decoder needs.

    Args:
        layers: blocks per stage, (3, 4, 6, 3) for ResNet34.
        width: channels of the stem and first stage (64 for the standard ResNet); stages have
            ``width * (1, 1, 2, 4, 8)`` channels at strides 2, 4, 8, 16, 32.
    Forward:
        image (B, 3, H, W) in [0, 1] -> dict ``s2``, ``s4``, ``s8``, ``s16``, ``s32`` maps
        (B, C_s, H/s, W/s) and ``global`` (B, 8 width), the average of ``s32``.
    """

    def __init__(self, layers: Sequence[int] = RESNET_LAYERS["resnet34"], width: int = 64):
        super().__init__()
        w = int(width)
        if len(layers) != 4:
            raise ValueError(f"a ResNet has 4 stages, got layers={list(layers)}")
        self.channels = {"s2": w, "s4": w, "s8": 2 * w, "s16": 4 * w, "s32": 8 * w, "global": 8 * w}
        self.stem = nn.Sequential(
            nn.Conv2d(3, w, 7, stride=2, padding=3, bias=False), nn.BatchNorm2d(w),
            nn.ReLU(inplace=True),
        )
        self.pool = nn.MaxPool2d(3, stride=2, padding=1)
        stages = []
        in_ch = w
        for i, n in enumerate(layers):
            out_ch = w * 2**i
            blocks = [BasicBlock(in_ch, out_ch, stride=1 if i == 0 else 2)]
            blocks += [BasicBlock(out_ch, out_ch) for _ in range(int(n) - 1)]
            stages.append(nn.Sequential(*blocks))
            in_ch = out_ch
        self.stages = nn.ModuleList(stages)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        if image.dim() != 4 or image.shape[1] != 3:
            raise ValueError(f"image must be (B, 3, H, W), got {tuple(image.shape)}")
        out = {}
        x = self.stem(image)
        out["s2"] = x
        x = self.pool(x)
        for name, stage in zip(("s4", "s8", "s16", "s32"), self.stages, strict=True):
            x = stage(x)
            out[name] = x
        out["global"] = x.mean(dim=(2, 3))
        return out
