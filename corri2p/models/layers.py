"""Small building blocks shared by the encoders, decoders and heads.

Point features are channels-first, ``(B, C, N)``; image features ``(B, C, H, W)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["mlp1d", "mlp2d", "ResidualConv", "UpBlock"]


def _mlp(conv, norm, in_ch: int, channels: Sequence[int], last_act: bool, bias: bool,
         last_bias: bool = True, dropout: float = 0.0) -> nn.Sequential:
    layers: list[nn.Module] = []
    prev = in_ch
    for i, c in enumerate(channels):
        last = i == len(channels) - 1
        act = (not last) or last_act
        layers.append(conv(prev, c, 1, bias=bias or (not act and last_bias)))
        if act:
            layers += [norm(c), nn.ReLU(inplace=True)]
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
        prev = c
    return nn.Sequential(*layers)


def mlp1d(in_ch: int, channels: Sequence[int], last_act: bool = True,
          bias: bool = False, last_bias: bool = True, dropout: float = 0.0) -> nn.Sequential:
    """A shared per-point MLP (PointNet): 1x1 Conv1d + BatchNorm + ReLU per layer,
    ``(B, in_ch, N) -> (B, channels[-1], N)``; the last layer is linear unless ``last_act``.

    Convolutions followed by BatchNorm have a bias only with ``bias``; a linear last layer has
    one unless ``last_bias`` is False. ``dropout > 0`` adds ``nn.Dropout(dropout)`` after each
    ReLU (none after a linear last layer)."""
    return _mlp(nn.Conv1d, nn.BatchNorm1d, in_ch, channels, last_act, bias, last_bias, dropout)


def mlp2d(in_ch: int, channels: Sequence[int], last_act: bool = True,
          bias: bool = False, last_bias: bool = True, dropout: float = 0.0) -> nn.Sequential:
    """The 2-D version of :func:`mlp1d` (1x1 Conv2d), ``(B, C, H, W)`` or ``(B, C, M, k)``."""
    return _mlp(nn.Conv2d, nn.BatchNorm2d, in_ch, channels, last_act, bias, last_bias, dropout)


class ResidualConv(nn.Module):
    """Two 3x3 conv-BN layers with a 3x3 conv-BN skip projection, then ReLU:
    ``relu(bn(conv(relu(bn(conv(x))))) + bn(conv_skip(x)))``, spatial size kept."""

    def __init__(self, in_ch: int, out_ch: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(in_ch, out_ch, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_ch),
            nn.ReLU(inplace=True),
            nn.Conv2d(out_ch, out_ch, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_ch),
        )
        self.skip = nn.Sequential(
            nn.Conv2d(in_ch, out_ch, 3, padding=1, bias=False), nn.BatchNorm2d(out_ch)
        )
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.body(x) + self.skip(x))


class UpBlock(nn.Module):
    """Res&pixelUp: bilinear x2 upsampling of the coarse map, concatenation with the skip map,
    two :class:`ResidualConv`. ``(B, Cc, h, w), (B, Cs, 2h, 2w) -> (B, out_ch, 2h, 2w)``."""

    def __init__(self, in_ch: int, out_ch: int):
        super().__init__()
        self.conv = nn.Sequential(ResidualConv(in_ch, out_ch), ResidualConv(out_ch, out_ch))

    def forward(self, coarse: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        up = nn.functional.interpolate(coarse, size=skip.shape[-2:], mode="bilinear",
                                       align_corners=False)
        return self.conv(torch.cat((up, skip), dim=1))
