"""Per-cell / per-point heads: L2-normalised descriptors, sigmoid overlap scores, class
logits (for the DeepI2P classification baselines)."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from .layers import mlp1d, mlp2d

__all__ = ["FeatureHead", "ScoreHead", "ClassHead", "SplitClassHead"]


def _mlp(spatial: bool):
    return mlp2d if spatial else mlp1d


class FeatureHead(nn.Module):
    """``normalize(MLP(x))``: (B, C, *S) -> (B, dim, *S) unit descriptors (hidden: [C, C]).
    ``bias=False``: the last convolution has no bias (official ``network.py``)."""

    def __init__(self, in_ch: int, dim: int, spatial: bool, bias: bool = True):
        super().__init__()
        self.mlp = _mlp(spatial)(in_ch, [in_ch, in_ch, dim], last_act=False, last_bias=bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.mlp(x), dim=1, p=2)


class ScoreHead(nn.Module):
    """``sigmoid(MLP(x))``: (B, C, *S) -> (B, *S) overlap scores in (0, 1).
    Hidden widths: image [C, C], points [C, C/2] (official). ``bias=False``: the last
    convolution has no bias (official ``network.py``)."""

    def __init__(self, in_ch: int, spatial: bool, bias: bool = True):
        super().__init__()
        hidden = [in_ch, in_ch] if spatial else [in_ch, in_ch // 2]
        self.mlp = _mlp(spatial)(in_ch, hidden + [1], last_act=False, last_bias=bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.mlp(x)).squeeze(1)


class ClassHead(nn.Module):
    """Logits ``MLP(x)``: (B, C, *S) -> (B, num_classes, *S)."""

    def __init__(self, in_ch: int, num_classes: int, spatial: bool = False,
                 hidden: list[int] | None = None):
        super().__init__()
        hidden = [in_ch // 2] if hidden is None else list(hidden)
        self.mlp = _mlp(spatial)(in_ch, hidden + [int(num_classes)], last_act=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp(x)


class SplitClassHead(nn.Module):
    """One shared per-point classifier whose logits are split into groups: DeepI2P's
    ``per_point_pn`` (official ``networks_united.py``: ``PointNet(736, [256, 256, 2 + h*w],
    dropout_list=[0.5, 0.5, 0])``, channels ``[:2]`` frustum, ``[2:]`` grid).

    ``MLP(x) = conv(... drop(relu(bn(conv(x)))))``: each hidden layer conv + BN + ReLU +
    Dropout(``dropout``), a linear last layer with ``sum(splits)`` outputs (with a bias, as the
    official ``EquivariantLayer``). Forward: (B, C, N) -> a tuple of (B, splits[i], N).
    """

    def __init__(self, in_ch: int, hidden: list[int], splits: list[int], dropout: float = 0.0):
        super().__init__()
        self.splits = [int(s) for s in splits]
        self.mlp = mlp1d(in_ch, list(hidden) + [sum(self.splits)], last_act=False,
                         dropout=dropout)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return tuple(t.contiguous() for t in self.mlp(x).split(self.splits, dim=1))
