"""Image and point decoders: fuse each modality's features with the weighted features of the
other and bring them back to 1/4 image resolution and to every point."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from .conf import SKIP_MODES, check_choice
from .layers import UpBlock, mlp1d
from .pointnet.ops import interpolate_features, knn

__all__ = ["ImageDecoder", "PointDecoder", "resize_skip"]


def resize_skip(x: torch.Tensor, size: tuple[int, int], mode: str = "bilinear") -> torch.Tensor:
    """Resize the /2 image map ``x`` (B, C, h2, w2) to the /4 grid ``size`` (B, C, h4, w4).

    - ``bilinear``: ``F.interpolate(..., mode="bilinear", align_corners=False)``; for an exact
      halving, the mean of each 2x2 block (source coordinate ``2i + 0.5``);
    - ``nearest``: ``F.interpolate(..., mode="nearest")``, source index ``floor(i h2 / h4)``;
      for an exact halving the pixel ``(2i, 2j)``, which is what the official code's
      ``F.interpolate(s2, scale_factor=0.5)`` (default mode nearest) takes. (The official call
      gives ``floor(h2 / 2)`` rows, so it only runs where ``h2`` is even; here the size is the
      /4 map's, ``ceil(h2 / 2)``, for any input.)
    """
    if check_choice("skip_mode", mode, SKIP_MODES) == "nearest":
        return F.interpolate(x, size=size, mode="nearest")
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


class ImageDecoder(nn.Module):
    """``[F_WP^32, F_I^32]`` -> Res&pixelUp with ``[F_WP^16, F_I^16]`` -> Res&pixelUp with
    ``F_I^8`` -> Res&pixelUp with ``[F_I^4, down(F_I^2)]``: a (B, out_ch, H/4, W/4) map.

    Args:
        img_ch: channels of the image encoder maps; pc_ch: of the point encoder.
        fused: whether weighted point features come in (False for fusion ``none``).
        skip_mode: how ``F_I^2`` is brought to the /4 grid, :func:`resize_skip`.
    Forward: image dict, P2IAF output (or None) -> (B, C_s4, H/4, W/4).
    """

    def __init__(self, img_ch: dict, pc_ch: dict, fused: bool = True,
                 skip_mode: str = "bilinear"):
        super().__init__()
        self.fused = fused
        self.skip_mode = check_choice("skip_mode", skip_mode, SKIP_MODES)
        wb = pc_ch["node_b"] if fused else 0
        wa = pc_ch["node_a"] if fused else 0
        c4, c8, c16, c32 = img_ch["s4"], img_ch["s8"], img_ch["s16"], img_ch["s32"]
        self.up16 = UpBlock(c32 + wb + c16 + wa, c16)
        self.up8 = UpBlock(c16 + c8, c8)
        self.up4 = UpBlock(c8 + c4 + img_ch["s2"], c4)
        self.out_ch = c4

    def forward(self, img: dict, to_image: dict | None) -> torch.Tensor:
        s32, s16 = img["s32"], img["s16"]
        if self.fused:
            s32 = torch.cat((to_image["s32"], s32), dim=1)
            s16 = torch.cat((to_image["s16"], s16), dim=1)
        x = self.up16(s32, s16)
        x = self.up8(x, img["s8"])
        s4 = torch.cat((img["s4"], resize_skip(img["s2"], tuple(img["s4"].shape[-2:]),
                                               self.skip_mode)), dim=1)
        return self.up4(x, s4)


class PointDecoder(nn.Module):
    """PointNet + pointUp decoder (official CorrI2P layout, channels scaled by (Ca, Cb, Cg)).

    node_b: ``PN([F_b, g_P, F_WI^32, g_I]) -> (2Cg, Cg, Cg)``; node_a: ``PN([F_a,
    interp_b->a, F_WI^16]) -> (Cg, 2Ca, 2Ca)``; each point: ``PN([interp_a->p, interp_b->p,
    first, second]) -> (4Ca, 4Ca, 2Ca)``. Interpolation over the ``k_interp`` nearest nodes,
    ``interp_eps`` added to their distance sum (:func:`~.pointnet.ops.interpolate_features`).

    Args:
        pc_ch: point encoder channels; img_ch: image encoder channels.
        fused: whether image information comes in (False for fusion ``none``: neither the
            weighted image features nor the image global feature).
        point_pn: False leaves out the last per-point PointNet: the output is then its input,
            ``[interp_a->p, interp_b->p, first, second]`` (2Ca + Cg + Ca/2 + Ca channels, 736
            at the paper size), for a classifier that takes its place (DeepI2P's own layout).
    Forward: points (B, N, 3), point dict, I2PAF output (or None), image global (B, Cig) ->
        (B, out_ch, N), ``out_ch`` 2Ca (or the 2Ca + Cg + 3Ca/2 above).
    """

    def __init__(self, pc_ch: dict, img_ch: dict, fused: bool = True, k_interp: int = 3,
                 point_pn: bool = True, interp_eps: float = 1e-8):
        super().__init__()
        self.fused = fused
        self.interp_eps = float(interp_eps)
        self.k_interp = int(k_interp)
        ca, cb, cg = pc_ch["node_a"], pc_ch["node_b"], pc_ch["global"]
        img_b = img_ch["s32"] + img_ch["global"] if fused else 0
        img_a = img_ch["s16"] if fused else 0
        self.node_b_pn = mlp1d(cb + cg + img_b, [2 * cg, cg, cg], last_act=False)
        self.node_a_pn = mlp1d(ca + cg + img_a, [cg, 2 * ca, 2 * ca], last_act=False)
        cat_ch = 2 * ca + cg + pc_ch["first"] + pc_ch["second"]
        self.point_pn = mlp1d(cat_ch, [4 * ca, 4 * ca, 2 * ca]) if point_pn else None
        self.out_ch = 2 * ca if point_pn else cat_ch

    def forward(self, points: torch.Tensor, pc: dict, to_points: dict | None,
                img_global: torch.Tensor | None) -> torch.Tensor:
        node_a, node_b = pc["node_a"], pc["node_b"]
        Mb = node_b.shape[1]
        parts = [pc["node_b_feat"], pc["global"][..., None].expand(-1, -1, Mb)]
        if self.fused:
            parts += [to_points["node_b"], img_global[..., None].expand(-1, -1, Mb)]
        up_b = self.node_b_pn(torch.cat(parts, dim=1))  # (B, Cg, Mb)

        k = min(self.k_interp, Mb)
        _, ab_idx = knn(node_a, node_b, k)
        eps = self.interp_eps
        parts = [pc["node_a_feat"], interpolate_features(node_a, node_b, up_b, ab_idx, eps)]
        if self.fused:
            parts.append(to_points["node_a"])
        up_a = self.node_a_pn(torch.cat(parts, dim=1))  # (B, 2Ca, Ma)

        _, pb_idx = knn(points, node_b, k)
        pa_idx = pc["point_knn_a"][..., :k]
        feats = torch.cat((interpolate_features(points, node_a, up_a, pa_idx, eps),
                           interpolate_features(points, node_b, up_b, pb_idx, eps),
                           pc["first"], pc["second"]), dim=1)
        return feats if self.point_pn is None else self.point_pn(feats)
