"""Weight initialisation of the point layers (``ModelConf.point_init``).

``default`` keeps PyTorch's initialisation (Kaiming-uniform convolutions, BatchNorm weight 1 and
bias 0). ``he_normal`` is what the official CorrI2P and DeepI2P code does to every layer it
builds from ``layers_pc.py`` (``EquivariantLayer``, ``MyConv2d``, ``MyLinear``: the SO-Net
encoder, the point-side attention logits and the point decoder): ``w ~ N(0, sqrt(2 / fan_in))``
with ``fan_in = in_channels x kernel elements`` (``in_features`` for a linear layer), bias 0;
BatchNorm weight 1, bias 0 (what ``MyConv2d`` sets; ``EquivariantLayer`` leaves PyTorch's,
which is the same). The official descriptor / score heads and the image layers are plain
``nn.Conv`` layers with PyTorch's initialisation, so they are not touched here.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch
from torch import nn

from .conf import POINT_INITS, check_choice

__all__ = ["fan_in", "he_normal_", "apply_point_init"]

_CONVS = (nn.Conv1d, nn.Conv2d, nn.Conv3d)
_NORMS = (nn.BatchNorm1d, nn.BatchNorm2d, nn.BatchNorm3d)


def fan_in(layer: nn.Module) -> int:
    """``in_channels x prod(kernel_size)`` of a convolution, ``in_features`` of a linear layer
    (divided by the groups, as the weight's own shape gives)."""
    w = layer.weight
    return int(w.shape[1]) * math.prod(int(k) for k in w.shape[2:])


@torch.no_grad()
def he_normal_(module: nn.Module) -> None:
    """Re-initialise every convolution / linear layer under ``module`` to ``N(0, sqrt(2 /
    fan_in))`` with a zero bias and every BatchNorm to weight 1, bias 0, in module order (one
    ``normal_`` draw per weight tensor from the global RNG)."""
    for m in module.modules():
        if isinstance(m, (*_CONVS, nn.Linear)):
            m.weight.normal_(0.0, math.sqrt(2.0 / fan_in(m)))
            if m.bias is not None:
                m.bias.zero_()
        elif isinstance(m, _NORMS) and m.affine:
            m.weight.fill_(1.0)
            m.bias.zero_()


def apply_point_init(modules: Iterable[nn.Module | None], mode: str) -> None:
    """Apply ``point_init`` ``mode`` to the point layers ``modules`` (None entries skipped):
    ``default`` changes nothing (and draws no random number), ``he_normal`` runs
    :func:`he_normal_` on each, in order."""
    if check_choice("point_init", mode, POINT_INITS) == "default":
        return
    for m in modules:
        if m is not None:
            he_normal_(m)
