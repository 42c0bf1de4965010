"""The DeepI2P classification network (Li and Lee, CVPR 2021) built from the shared slots.

Same image and point encoders as CorrI2P; image-to-point attention by a *mean* (DeepI2P's
attention, ``fusion.mode = mean``) instead of a softmax; the CorrI2P point decoder; per-point
2-class frustum logits (in / out of the camera frustum) and grid logits over the
``stride x stride``-pixel cells of the input image (``conf.stride``: 32 at the paper profile,
80 classes at 160x512).

Heads by ``conf.head_hidden``: empty, two separate heads after the decoder's last per-point
PointNet; non-empty, DeepI2P's own layout (official ``models/networks_united.py``,
``per_point_pn``): one shared classifier ``[interp_a, interp_b, first, second] (736) ->
head_hidden (256, 256) -> 2 + h*w`` in place of that PointNet, Dropout(``head_dropout``, 0.5
there) after each hidden ReLU, channels ``[:2]`` the frustum logits and ``[2:]`` the grid.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from .conf import network_options
from .corri2p import build_encoders, encode_pair
from .decoders import PointDecoder
from .fusion import I2PAF
from .heads import ClassHead, SplitClassHead
from .init import apply_point_init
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

    Switches of the config (:class:`~corri2p.models.conf.ModelConf`): ``head_hidden`` /
    ``head_dropout`` (the heads, see the module doc), ``point_init`` (every point layer: the
    encoder, I2PAF, the decoder and the heads, all ``layers_pc`` PointNets in DeepI2P),
    ``cluster_mean`` and ``interp_eps`` (the encoder's cluster means, the decoder's
    interpolation); ``head_bias``, ``skip_mode`` and ``attention_bias`` are CorrI2P's and
    ignored here (DeepI2P has no point-to-image attention).
    """

    def __init__(self, conf: Any):
        super().__init__()
        self.conf = conf
        self.options = opts = network_options(conf)
        if opts.head_dropout > 0 and not opts.head_hidden:
            raise ValueError("head_dropout needs the shared classifier: set head_hidden "
                             "(DeepI2P: [256, 256])")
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
        shared = bool(opts.head_hidden)
        self.pc_decoder = PointDecoder(pc_ch, img_ch, fused=True, k_interp=pe.k_interp,
                                       point_pn=not shared, interp_eps=opts.interp_eps)
        c = self.pc_decoder.out_ch
        cells = self.grid_hw[0] * self.grid_hw[1]
        if shared:
            self.classifier = SplitClassHead(c, list(opts.head_hidden), [2, cells],
                                             dropout=opts.head_dropout)
        else:
            self.frustum_head = ClassHead(c, 2)
            self.grid_head = ClassHead(c, cells, hidden=[c])
        apply_point_init(self.point_layers(), opts.point_init)

    def point_layers(self) -> list[nn.Module]:
        """The layers ``point_init`` re-initialises: encoder, I2PAF, decoder and the heads
        (DeepI2P builds them all from ``layers_pc.py``, He-normal)."""
        heads = [self.classifier] if hasattr(self, "classifier") else [self.frustum_head,
                                                                        self.grid_head]
        return [self.pc_encoder, self.i2p, self.pc_decoder, *heads]

    def _heads(self, pc_map: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(frustum logits (B, 2, N), grid logits (B, h*w, N)) of the decoder output."""
        if hasattr(self, "classifier"):
            frustum, grid = self.classifier(pc_map)
            return frustum, grid
        return self.frustum_head(pc_map), self.grid_head(pc_map)

    def forward(self, batch: dict, generator: torch.Generator | None = None
                ) -> dict[str, torch.Tensor]:
        points = batch["points"]
        img, pc, node_a, node_b = encode_pair(self, batch, generator)
        pc_map = self.pc_decoder(points, pc, self.i2p(pc, img), img["global"])
        frustum, grid = self._heads(pc_map)
        return {
            "frustum_logits": frustum,
            "pc_score": frustum.softmax(dim=1)[:, 1],
            "grid_logits": grid,
            "node_a": node_a,
            "node_b": node_b,
        }
