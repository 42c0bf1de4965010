"""CorrI2P training losses and their ground truth.

Ground truth at the output grid (stride s = 4): cell intrinsics ``K_cell`` from the input
image's ``K`` (``corri2p.geometry.scale_intrinsics(K, 1/s)``, so the centre of cell (i, j) is
cell coordinate (i, j)); a point is *in the image* when ``z > 0`` and its projection lies in
the grid; a cell is in the overlap when an in-image point falls in it.

Per sample: n in-image points (and the cells they fall in), n out-of-image points and n empty
cells (``sample_pairs``). Descriptor loss on the n x n cosine-distance matrix between the
sampled cells (rows) and points (columns), a pair being positive when the point projects within
``safe_radius`` cells of the cell centre; detector loss ``mean(1 - s_in) + mean(s_out)`` over
cells and points; total ``L_desc + det_weight L_det``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from .geometry import grid_intrinsics

__all__ = [
    "LossConf",
    "cell_intrinsics",
    "overlap_ground_truth",
    "sample_from_mask",
    "sample_pairs",
    "descriptor_loss",
    "circle_loss_floor",
    "detector_loss",
    "corri2p_loss",
]


@dataclass
class LossConf:
    num_samples: int = 512  # n in-image points, out-of-image points and empty cells per sample
    pos_margin: float = 0.2
    neg_margin: float = 1.8
    scale: float = 10.0  # log-scale of the circle form
    safe_radius: float = 1.0  # cells
    det_weight: float = 0.5
    form: str = "circle"  # circle (official code) | hardest (paper Eqs. 3-5)
    cell_convention: str = "centre"  # centre (suite) | corner (official: half-cell bias)
    # DeepI2P classifier (corri2p.methods.deepi2p): focal loss on the frustum labels
    focal_alpha: float = 0.5
    focal_gamma: float = 2.0
    focal_weight: float = 50.0


def cell_intrinsics(K: torch.Tensor, stride: int = 4, convention: str = "centre") -> torch.Tensor:
    """Intrinsics of the output grid at ``1/stride`` resolution, (B, 3, 3) or (3, 3).

    ``centre``: ``scale_intrinsics(K, 1/stride)`` (half-pixel aligned: cell (i, j) has its
    centre at cell coordinate (i, j)). ``corner``: the official ``K / stride`` (cell (i, j)
    covers [i, i+1) x [j, j+1), its integer coordinate is its corner).
    """
    Kc = grid_intrinsics(K.detach().cpu().double().numpy(), stride, convention)
    return torch.from_numpy(np.ascontiguousarray(Kc)).to(K.device, torch.float32)


def overlap_ground_truth(
    K: torch.Tensor,
    T_cam_pc: torch.Tensor,
    points: torch.Tensor,
    image_hw: tuple[int, int],
    stride: int = 4,
    convention: str = "centre",
) -> dict[str, torch.Tensor]:
    """Per-point in-image masks and cell coordinates at the output grid.

    ``X_cam = R X_pc + t``, ``(u, v) = (fx X/Z + cx, fy Y/Z + cy)`` with the cell intrinsics;
    cell index ``(floor(u + 0.5), floor(v + 0.5))`` (``floor(u)`` for ``corner``).

    Args:
        K: (B, 3, 3) intrinsics of the input image (H x W); T_cam_pc: (B, 4, 4);
        points: (B, N, 3) in frame pc; image_hw: (H, W) of the input image.
    Returns dict:
        ``uv`` (B, N, 2) cell coordinates, ``z`` (B, N), ``in_image`` (B, N) bool,
        ``cell`` (B, N) flat cell index ``row * w + col`` (-1 outside),
        ``overlap`` (B, h, w) bool, ``K_cell`` (B, 3, 3).
    """
    H, W = image_hw
    h, w = H // stride, W // stride
    K_cell = cell_intrinsics(K, stride, convention)
    T = T_cam_pc.to(points.dtype)
    pts = points.detach()
    cam = pts @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]
    z = cam[..., 2]
    p = cam @ K_cell.transpose(1, 2)
    uv = p[..., :2] / p[..., 2:3].clamp(min=1e-6)
    off = 0.5 if convention == "centre" else 0.0
    col = torch.floor(uv[..., 0] + off)
    row = torch.floor(uv[..., 1] + off)
    inside = (z > 1e-6) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    cell = torch.where(inside, row.clamp(0, h - 1).long() * w + col.clamp(0, w - 1).long(),
                       torch.full_like(row, -1).long())
    B = points.shape[0]
    overlap_cnt = torch.zeros(B, h * w, device=points.device).scatter_add_(
        1, cell.clamp(min=0), inside.float())
    overlap = overlap_cnt > 0
    return {"uv": uv, "z": z, "in_image": inside, "cell": cell,
            "overlap": overlap.reshape(B, h, w), "K_cell": K_cell}


def sample_from_mask(mask: torch.Tensor, k: int, generator: torch.Generator | None = None
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """k random indices of True entries per row: without replacement when a row has at least
    k, else each available index repeated in turn. (B, L) bool -> ((B, k) long, (B,) bool
    row has any)."""
    B, L = mask.shape
    keys = torch.rand(B, L, generator=generator).to(mask.device)
    keys = torch.where(mask, keys, torch.full_like(keys, -1.0))
    order = keys.argsort(dim=1, descending=True)
    count = mask.sum(dim=1)
    src = torch.arange(k, device=mask.device)[None] % count.clamp(min=1)[:, None]
    return order.gather(1, src), count > 0


def sample_pairs(gt: dict, num: int = 512, generator: torch.Generator | None = None
                 ) -> dict[str, torch.Tensor]:
    """The training samples of :func:`corri2p_loss` from :func:`overlap_ground_truth`.

    Returns dict of (B, n) indices: ``pc_in`` (in-image points), ``img_in`` (their cells),
    ``pc_out`` (out-of-image points), ``img_out`` (empty cells), and (B,) validity flags
    ``has_in``, ``has_out``, ``has_empty``.
    """
    pc_in, has_in = sample_from_mask(gt["in_image"], num, generator)
    pc_out, has_out = sample_from_mask(~gt["in_image"], num, generator)
    img_out, has_empty = sample_from_mask(~gt["overlap"].flatten(1), num, generator)
    img_in = gt["cell"].gather(1, pc_in).clamp(min=0)
    return {"pc_in": pc_in, "img_in": img_in, "pc_out": pc_out, "img_out": img_out,
            "has_in": has_in, "has_out": has_out, "has_empty": has_empty}


def circle_loss_floor(n: int, scale: float = 10.0) -> float:
    """The value of the circle-form descriptor loss when every margin holds:
    ``2 log(1 + n^2) / scale`` (each of the n masked or satisfied entries adds exp(0))."""
    return 2.0 * math.log1p(n * n) / scale


def descriptor_loss(
    img_feat: torch.Tensor,
    pc_feat: torch.Tensor,
    pos_mask: torch.Tensor,
    pos_margin: float = 0.2,
    neg_margin: float = 1.8,
    scale: float = 10.0,
    form: str = "circle",
) -> torch.Tensor:
    """Per-sample descriptor loss, (B,).

    ``d_ij = 1 - <F_I,i, F_P,j>`` (unit features), rows i = cells, columns j = points,
    ``pos_mask`` (B, n, n) the positive pairs.

    - ``circle`` (official code): ``lse_p = logsumexp_j s (d_ij - m_p) [d_ij - m_p]_+`` over
      positives, ``lse_n = logsumexp_j s (m_n - d_ij) [m_n - d_ij]_+`` over negatives (the
      brackets detached), ``L = mean_i softplus(lse_p + lse_n) / s`` plus the same over
      columns. Its minimum is :func:`circle_loss_floor`, not 0.
    - ``hardest`` (paper Eq. 5): ``mean_i [d_ii - m_p]_+ + [m_n - min_{j neg} d_ij]_+``,
      zero when the margins hold.
    Args:
        img_feat, pc_feat: (B, C, n); pos_mask: (B, n, n) bool.
    """
    d = 1.0 - torch.einsum("bci,bcj->bij", img_feat, pc_feat)
    pos = pos_mask.to(d.dtype)
    if form == "hardest":
        d_pos = torch.diagonal(d, dim1=1, dim2=2)
        d_neg = (d + 1e5 * pos).amin(dim=2)
        return (F.relu(d_pos - pos_margin) + F.relu(neg_margin - d_neg)).mean(dim=1)
    if form != "circle":
        raise ValueError(f"descriptor loss form must be circle or hardest, got {form!r}")
    dp = d - 1e5 * (1.0 - pos)
    wp = F.relu(dp - pos_margin).detach()
    lp = scale * (dp - pos_margin) * wp
    dn = d + 1e5 * pos
    wn = F.relu(neg_margin - dn).detach()
    ln = scale * (neg_margin - dn) * wn
    rows = F.softplus(torch.logsumexp(lp, dim=2) + torch.logsumexp(ln, dim=2)) / scale
    cols = F.softplus(torch.logsumexp(lp, dim=1) + torch.logsumexp(ln, dim=1)) / scale
    return (rows + cols).mean(dim=1)


def detector_loss(img_in: torch.Tensor, img_out: torch.Tensor, pc_in: torch.Tensor,
                  pc_out: torch.Tensor) -> torch.Tensor:
    """``mean(1 - s_I,in) + mean(1 - s_P,in) + mean(s_I,out) + mean(s_P,out)`` per sample:
    four (B, n) score tensors -> (B,)."""
    return (1 - img_in).mean(1) + (1 - pc_in).mean(1) + img_out.mean(1) + pc_out.mean(1)


def _masked_mean(values: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    w = valid.to(values.dtype)
    return (values * w).sum() / w.sum().clamp(min=1.0)


def corri2p_loss(out: dict, batch: dict, conf: Any = None,
                 generator: torch.Generator | None = None
                 ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Total CorrI2P loss ``L_desc + det_weight L_det`` of a forward pass.

    Args:
        out: model outputs (``img_feat`` (B, c, h, w), ``img_score`` (B, h, w), ``pc_feat``
            (B, c, N), ``pc_score`` (B, N)); batch: ``K``, ``T_cam_pc``, ``points``, ``image``.
        conf: a :class:`LossConf` (defaults if None).
    Returns:
        (loss, parts) with parts ``desc``, ``det`` (detached scalars) and ``gt``, ``samples``.
    """
    conf = conf if conf is not None else LossConf()
    H, W = batch["image"].shape[-2:]
    h, w = out["img_score"].shape[-2:]
    stride = H // h
    gt = overlap_ground_truth(batch["K"], batch["T_cam_pc"], batch["points"], (H, W), stride,
                              conf.cell_convention)
    smp = sample_pairs(gt, conf.num_samples, generator)
    B, C = out["pc_feat"].shape[:2]
    n = conf.num_samples

    def take(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:  # (B, C, L), (B, n)
        return x.gather(2, idx[:, None].expand(B, x.shape[1], n))

    img_feat = out["img_feat"].flatten(2)
    img_score = out["img_score"].flatten(1)
    f_img = take(img_feat, smp["img_in"])
    f_pc = take(out["pc_feat"], smp["pc_in"])
    cells = smp["img_in"]
    cell_xy = torch.stack(((cells % w).float(), torch.div(cells, w, rounding_mode="floor")
                           .float()), dim=-1)  # (B, n, 2) cell coordinates
    uv = gt["uv"].gather(1, smp["pc_in"][..., None].expand(B, n, 2))
    pos_mask = torch.cdist(cell_xy, uv) <= conf.safe_radius
    desc = descriptor_loss(f_img, f_pc, pos_mask, conf.pos_margin, conf.neg_margin, conf.scale,
                           conf.form)
    l_desc = _masked_mean(desc, smp["has_in"])
    det_in = (1 - img_score.gather(1, smp["img_in"])).mean(1) + \
        (1 - out["pc_score"].gather(1, smp["pc_in"])).mean(1)
    l_det = _masked_mean(det_in, smp["has_in"]) + \
        _masked_mean(img_score.gather(1, smp["img_out"]).mean(1), smp["has_empty"]) + \
        _masked_mean(out["pc_score"].gather(1, smp["pc_out"]).mean(1), smp["has_out"])
    loss = l_desc + conf.det_weight * l_det
    return loss, {"desc": l_desc.detach(), "det": l_det.detach(), "gt": gt, "samples": smp}
