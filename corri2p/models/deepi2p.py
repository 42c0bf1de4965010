"""The DeepI2P classification network (Li and Lee, CVPR 2021) built from the shared slots.

Same image and point encoders as CorrI2P; image-to-point attention by a *mean* (DeepI2P's
attention, ``fusion.mode = mean``) instead of a softmax; the CorrI2P point decoder; two per-point
heads: 2-class frustum logits (in / out of the camera frustum) and grid logits over the
``stride x stride``-pixel cells of the input image (``conf.stride``: 32 at the paper profile,
80 classes at 160x512).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from .corri2p import build_encoders, encode_pair
from .decoders import PointDecoder
from .fusion import I2PAF
from .heads import ClassHead
from .registry import register_model
from .resnet import encoder_grid

__all__ = ["DeepI2P", "grid_shape"]


def grid_shape(image_hw: tuple[int, int], stride: int) -> tuple[int, int]:
    """(rows, cols) of the classification grid: ``(H / stride, W / stride)``."""
    H, W = image_hw
    if H % stride or W % stride:
        raise ValueError(f"image size {image_hw} is not a multiple of the grid stride {stride}")
    return H // stride, W // stride


@register_model("deepi2p")
class DeepI2P(nn.Module):
    """DeepI2P frustum and grid classifier.

    Forward: the batch dict of :class:`~corri2p.models.corri2p.CorrI2P` -> dict:

    - ``frustum_logits`` (B, 2, N) (class 1: in the image), ``pc_score`` (B, N) = softmax[1];
    - ``grid_logits`` (B, h*w, N) over the grid cells ``row * w + col`` of
      :func:`grid_shape`;
    - ``node_a``, ``node_b`` the nodes used.
    """

    def __init__(self, conf: Any):
        super().__init__()
        self.conf = conf
        self.image_hw = (int(conf.image_hw[0]), int(conf.image_hw[1]))
        self.stride = int(conf.stride)
        self.grid_hw = grid_shape(self.image_hw, self.stride)
        if conf.fusion.mode not in ("mean", "softmax"):
            raise ValueError(f"DeepI2P needs an attention fusion (mean), got {conf.fusion.mode!r}")
        self.img_encoder, self.pc_encoder = build_encoders(conf)
        img_ch, pc_ch = self.img_encoder.channels, self.pc_encoder.channels
        H, W = self.image_hw
        cells32 = encoder_grid(H, 32) * encoder_grid(W, 32)
        cells16 = encoder_grid(H, 16) * encoder_grid(W, 16)
        self.i2p = I2PAF(pc_ch, img_ch, cells32, cells16, hidden=conf.fusion.hidden,
                         mode=conf.fusion.mode)
        pe = conf.point_encoder
        self.pc_decoder = PointDecoder(pc_ch, img_ch, fused=True, k_interp=pe.k_interp)
        c = self.pc_decoder.out_ch
        self.frustum_head = ClassHead(c, 2)
        self.grid_head = ClassHead(c, self.grid_hw[0] * self.grid_hw[1], hidden=[c])

    def forward(self, batch: dict, generator: torch.Generator | None = None
                ) -> dict[str, torch.Tensor]:
        points = batch["points"]
        img, pc, node_a, node_b = encode_pair(self, batch, generator)
        pc_map = self.pc_decoder(points, pc, self.i2p(pc, img), img["global"])
        frustum = self.frustum_head(pc_map)
        return {
            "frustum_logits": frustum,
            "pc_score": frustum.softmax(dim=1)[:, 1],
            "grid_logits": self.grid_head(pc_map),
            "node_a": node_a,
            "node_b": node_b,
        }
