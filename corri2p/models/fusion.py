"""Symmetric cross-attention fusion: I2PAF (point nodes attend over image cells) and P2IAF
(image cells attend over point nodes).

For a query feature ``f_q`` and the other modality's global feature ``g``, an MLP (1x1 convs)
gives one logit per key, ``a = MLP([f_q, g]) in R^L``; the weighted feature is
``sum_l w_l v_l`` with, by ``mode``:

- ``softmax``: ``w = softmax(a)`` (CorrI2P);
- ``mean``: ``w = a / L``, the mean over keys of ``a_l v_l`` (DeepI2P's attention);
- ``none``: no fusion (the attention ablation); the modules return None.

The number of keys L (image cells, point nodes) is fixed at construction, so the I2PAF MLPs
depend on the image size (as in the official code).
"""

from __future__ import annotations

import torch
from torch import nn

from .layers import mlp1d, mlp2d
from .resnet import encoder_grid

__all__ = ["FUSION_MODES", "AttentionFusion", "I2PAF", "P2IAF", "CrossFusion"]

FUSION_MODES = ("softmax", "mean", "none")


class AttentionFusion(nn.Module):
    """One attention level.

    Args:
        query_ch: channels of the query features; global_ch: of the other global feature.
        hidden: hidden widths of the logit MLP; num_keys: L.
        spatial: queries are an image map (B, C, H, W) (else points (B, C, M)).
        mode: ``softmax`` or ``mean``.
        last_bias: whether the logit MLP's last convolution has a bias (the official CorrI2P
            point-to-image attention has none).
    Forward:
        query (B, Cq, *Q), other_global (B, Cg), values (B, Cv, L) -> (B, Cv, *Q).
    """

    def __init__(self, query_ch: int, global_ch: int, hidden: list[int], num_keys: int,
                 spatial: bool, mode: str = "softmax", last_bias: bool = True):
        super().__init__()
        if mode not in ("softmax", "mean"):
            raise ValueError(f"attention mode must be softmax or mean, got {mode!r}")
        self.mode = mode
        self.num_keys = int(num_keys)
        self.spatial = spatial
        mlp = mlp2d if spatial else mlp1d
        self.logits = mlp(query_ch + global_ch, list(hidden) + [self.num_keys], last_act=False,
                          last_bias=last_bias)

    def weights(self, query: torch.Tensor, other_global: torch.Tensor) -> torch.Tensor:
        """Attention weights (B, L, *Q)."""
        g = other_global.reshape(*other_global.shape, *([1] * (query.dim() - 2)))
        a = self.logits(torch.cat((query, g.expand(-1, -1, *query.shape[2:])), dim=1))
        return a.softmax(dim=1) if self.mode == "softmax" else a / self.num_keys

    def forward(self, query: torch.Tensor, other_global: torch.Tensor,
                values: torch.Tensor) -> torch.Tensor:
        if values.shape[2] != self.num_keys:
            raise ValueError(f"attention built for {self.num_keys} keys, got {values.shape[2]}")
        w = self.weights(query, other_global)
        B, L = w.shape[:2]
        out = torch.bmm(values, w.reshape(B, L, -1))  # (B, Cv, Q)
        return out.reshape(B, values.shape[1], *query.shape[2:])


class I2PAF(nn.Module):
    """Image-to-point attention: node_b attends over the /32 cells, node_a over the /16 cells.

    Forward: point-encoder dict, image-encoder dict -> ``{"node_b": (B, C_s32, Mb),
    "node_a": (B, C_s16, Ma)}`` weighted image features.
    """

    def __init__(self, pc_ch: dict, img_ch: dict, cells_s32: int, cells_s16: int,
                 hidden: int = 256, mode: str = "softmax"):
        super().__init__()
        self.att_b = AttentionFusion(pc_ch["node_b"], img_ch["global"], [hidden], cells_s32,
                                     spatial=False, mode=mode)
        self.att_a = AttentionFusion(pc_ch["node_a"], img_ch["global"], [hidden], cells_s16,
                                     spatial=False, mode=mode)

    def forward(self, pc: dict, img: dict) -> dict[str, torch.Tensor]:
        s32, s16 = img["s32"].flatten(2), img["s16"].flatten(2)
        return {
            "node_b": self.att_b(pc["node_b_feat"], img["global"], s32),
            "node_a": self.att_a(pc["node_a_feat"], img["global"], s16),
        }


class P2IAF(nn.Module):
    """Point-to-image attention: each /32 cell attends over node_b, each /16 cell over node_a.

    Forward: image-encoder dict, point-encoder dict -> ``{"s32": (B, Cb, H/32, W/32),
    "s16": (B, Ca, H/16, W/16)}`` weighted point features. ``logit_bias``: whether the logit
    MLPs' last convolutions have a bias (official CorrI2P: none).
    """

    def __init__(self, img_ch: dict, pc_ch: dict, num_node_b: int, num_node_a: int,
                 mode: str = "softmax", logit_bias: bool = True):
        super().__init__()
        c32, c16 = img_ch["s32"], img_ch["s16"]
        self.att_32 = AttentionFusion(c32, pc_ch["global"], [c32, c32], num_node_b,
                                      spatial=True, mode=mode, last_bias=logit_bias)
        self.att_16 = AttentionFusion(c16, pc_ch["global"], [c16, c16], num_node_a,
                                      spatial=True, mode=mode, last_bias=logit_bias)

    def forward(self, img: dict, pc: dict) -> dict[str, torch.Tensor]:
        return {
            "s32": self.att_32(img["s32"], pc["global"], pc["node_b_feat"]),
            "s16": self.att_16(img["s16"], pc["global"], pc["node_a_feat"]),
        }


class CrossFusion(nn.Module):
    """Both directions; with ``mode="none"`` it holds no parameters and returns Nones.
    ``p2i_bias``: :class:`P2IAF`'s ``logit_bias``.

    Forward: image dict, point dict -> ``(to_points, to_image)``, the outputs of
    :class:`I2PAF` and :class:`P2IAF` (or ``(None, None)``).
    """

    def __init__(self, img_ch: dict, pc_ch: dict, image_hw: tuple[int, int], num_node_a: int,
                 num_node_b: int, mode: str = "softmax", hidden: int = 256,
                 p2i_bias: bool = True):
        super().__init__()
        if mode not in FUSION_MODES:
            raise ValueError(f"fusion mode must be one of {FUSION_MODES}, got {mode!r}")
        self.mode = mode
        H, W = image_hw
        if mode == "none":
            self.i2p = self.p2i = None
        else:
            cells32 = encoder_grid(H, 32) * encoder_grid(W, 32)
            cells16 = encoder_grid(H, 16) * encoder_grid(W, 16)
            self.i2p = I2PAF(pc_ch, img_ch, cells32, cells16, hidden=hidden, mode=mode)
            self.p2i = P2IAF(img_ch, pc_ch, num_node_b, num_node_a, mode=mode,
                             logit_bias=p2i_bias)

    def forward(self, img: dict, pc: dict) -> tuple[dict | None, dict | None]:
        if self.mode == "none":
            return None, None
        return self.i2p(pc, img), self.p2i(img, pc)
