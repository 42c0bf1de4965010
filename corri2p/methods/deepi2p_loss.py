"""DeepI2P training: labels, focal + cross-entropy loss, validation; registered with the trainer
as method ``deepi2p`` (``register()``, called on import of :mod:`corri2p.methods`).

Labels (input-image resolution, pixel-centre convention): a point is in the frustum when
``z > 0`` and its projection ``(u, v)`` lies in ``[-0.5, W - 0.5) x [-0.5, H - 0.5)``; its grid
class is ``row * w + col`` with ``col = floor((u + 0.5) / s)``, ``row = floor((v + 0.5) / s)``,
``s`` the grid cell size (``model.stride``) and ``w = W / s``; this is
:func:`corri2p.losses.overlap_ground_truth` at stride ``s``.

Loss: ``L = 50 FL(frustum) + CE(grid | in-frustum points)`` with the focal loss
``FL = -alpha_t (1 - p_t)^gamma log p_t`` (alpha 0.5, gamma 2), both means over points.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from ..losses import overlap_ground_truth
from ..metrics import mean_overlap_scores, overlap_scores

__all__ = ["FOCAL_ALPHA", "FOCAL_GAMMA", "FOCAL_WEIGHT", "deepi2p_labels", "focal_loss",
           "deepi2p_loss", "validate_deepi2p", "register"]

FOCAL_ALPHA = 0.5
FOCAL_GAMMA = 2.0
FOCAL_WEIGHT = 50.0


def deepi2p_labels(K: torch.Tensor, T_cam_pc: torch.Tensor, points: torch.Tensor,
                   image_hw: tuple[int, int], stride: int) -> dict[str, torch.Tensor]:
    """Frustum and grid labels (see module doc).

    Args: K (B, 3, 3) of the H x W input image; T_cam_pc (B, 4, 4); points (B, N, 3).
    Returns: ``in_image`` (B, N) bool, ``cell`` (B, N) long (-1 outside), ``K_cell`` (B, 3, 3)
    the grid intrinsics ``scale_intrinsics(K, 1/stride)``.
    """
    gt = overlap_ground_truth(K, T_cam_pc, points, image_hw, stride, "centre")
    return {"in_image": gt["in_image"], "cell": gt["cell"], "K_cell": gt["K_cell"]}


def focal_loss(logits: torch.Tensor, target: torch.Tensor, alpha: float = FOCAL_ALPHA,
               gamma: float = FOCAL_GAMMA) -> torch.Tensor:
    """Mean binary focal loss of 2-class logits (B, 2, N) against a (B, N) {0, 1} target:
    ``-alpha_t (1 - p_t)^gamma log p_t``, ``alpha_t = alpha`` for class 1, ``1 - alpha``
    for class 0."""
    logp = F.log_softmax(logits, dim=1)
    t = target.long()
    logp_t = logp.gather(1, t[:, None]).squeeze(1)
    p_t = logp_t.exp()
    alpha_t = torch.where(t == 1, torch.full_like(p_t, alpha), torch.full_like(p_t, 1 - alpha))
    return (-alpha_t * (1 - p_t).pow(gamma) * logp_t).mean()


def deepi2p_loss(out: dict, batch: dict, conf: Any = None,
                 generator: torch.Generator | None = None
                 ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """``FOCAL_WEIGHT * focal(frustum) + CE(grid of in-frustum points)`` of a forward pass.

    ``conf`` (the trainer's loss config) may carry ``focal_alpha``, ``focal_gamma`` and
    ``focal_weight``; otherwise the DeepI2P values are used. Returns (loss, parts) with parts
    ``desc`` (the grid cross-entropy, for the trainer's log), ``det`` (the weighted focal loss),
    ``frustum_acc`` and ``grid_acc`` (detached).
    """
    alpha = float(getattr(conf, "focal_alpha", FOCAL_ALPHA))
    gamma = float(getattr(conf, "focal_gamma", FOCAL_GAMMA))
    weight = float(getattr(conf, "focal_weight", FOCAL_WEIGHT))
    H, W = batch["image"].shape[-2:]
    n_cells = out["grid_logits"].shape[1]
    stride = _stride_of(H, W, n_cells)
    lab = deepi2p_labels(batch["K"], batch["T_cam_pc"], batch["points"], (H, W), stride)
    inside = lab["in_image"]
    l_frustum = weight * focal_loss(out["frustum_logits"], inside, alpha, gamma)
    ce = F.cross_entropy(out["grid_logits"], lab["cell"].clamp(min=0), reduction="none")
    l_grid = (ce * inside).sum() / inside.sum().clamp(min=1)
    with torch.no_grad():
        f_acc = (out["frustum_logits"].argmax(1) == inside.long()).float().mean()
        g_hit = (out["grid_logits"].argmax(1) == lab["cell"]) & inside
        g_acc = g_hit.sum() / inside.sum().clamp(min=1)
    return l_frustum + l_grid, {"desc": l_grid.detach(), "det": l_frustum.detach(),
                                "frustum_acc": f_acc, "grid_acc": g_acc, "labels": lab}


def _stride_of(H: int, W: int, n_cells: int) -> int:
    """The grid cell size s with ``(H / s) (W / s) = n_cells``."""
    s = int(round((H * W / n_cells) ** 0.5))
    if (H // s) * (W // s) != n_cells:
        raise ValueError(f"{n_cells} grid classes do not tile a {H}x{W} image")
    return s


@torch.no_grad()
def validate_deepi2p(model: torch.nn.Module, loader: Any, device: torch.device,
                     threshold: float = 0.9, solver_name: str = "epnp_ransac_paper",
                     max_pairs: int = 0, seed: int = 0, cell_convention: str = "centre"
                     ) -> dict[str, float]:
    """Frustum overlap recall / precision / F2 (predicted in: softmax > 0.5) and grid accuracy
    on the in-frustum points over (up to ``max_pairs``) pairs. The trainer's signature; the
    score threshold, solver and cell convention do not apply to a classifier."""
    del threshold, solver_name, cell_convention
    was_training = model.training
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    scores, hits, total, seen = [], 0, 0, 0
    for batch in loader:
        batch = {k: v.to(device) if torch.is_tensor(v) else v for k, v in batch.items()}
        out = model(batch, generator=gen)
        H, W = batch["image"].shape[-2:]
        stride = _stride_of(H, W, out["grid_logits"].shape[1])
        lab = deepi2p_labels(batch["K"], batch["T_cam_pc"], batch["points"], (H, W), stride)
        pred_in = (out["pc_score"] > 0.5).cpu().numpy()
        gt_in = lab["in_image"].cpu().numpy()
        cls = out["grid_logits"].argmax(1).cpu().numpy()
        cell = lab["cell"].cpu().numpy()
        for b in range(pred_in.shape[0]):
            if max_pairs and seen >= max_pairs:
                break
            scores.append(overlap_scores(pred_in[b], gt_in[b]))
            hits += int((cls[b] == cell[b])[gt_in[b]].sum())
            total += int(gt_in[b].sum())
            seen += 1
    model.train(was_training)
    res: dict[str, float] = {"val_pairs": float(seen), "grid_acc": hits / max(total, 1)}
    stacked = {k: np.array([s[k] for s in scores]) for k in ("recall", "precision", "f2")}
    for k, v in mean_overlap_scores(stacked).items():
        res[f"pc_{k}"] = float(v)
    return res


def register() -> None:
    """Register the ``deepi2p`` model and its trainer method (loss, validation); idempotent."""
    from ..models import deepi2p as _model  # noqa: F401  (registers the model)
    from ..train.trainer import METHODS, register_method

    if "deepi2p" not in METHODS:
        register_method("deepi2p", deepi2p_loss, validate_deepi2p)
