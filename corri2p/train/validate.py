"""Validation of a CorrI2P-style model: overlap detection scores and pose errors.

Pose (protocol): every cell and every point with score > threshold; each selected point is
matched to the selected cell of smallest cosine distance; the pose solver (default
``epnp_ransac_paper``) runs on (cell coordinates, points, K_cell).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ..losses import overlap_ground_truth
from ..metrics import (
    mean_overlap_scores,
    overlap_scores,
    pose_errors,
    summarize_all_pairs,
    summarize_successful,
)

__all__ = ["correspondences", "estimate_pose", "validate"]


def correspondences(img_feat: np.ndarray, img_score: np.ndarray, pc_feat: np.ndarray,
                    pc_score: np.ndarray, points: np.ndarray, threshold: float = 0.9
                    ) -> tuple[np.ndarray, np.ndarray]:
    """One-directional nearest-cell matches of the confident points of one pair.

    Args: img_feat (c, h, w), img_score (h, w), pc_feat (c, N), pc_score (N,), points (N, 3).
    Returns: uv (M, 2) cell coordinates (column, row) and xyz (M, 3).
    """
    rows, cols = np.nonzero(img_score > threshold)
    sel = np.nonzero(pc_score > threshold)[0]
    if len(rows) == 0 or len(sel) == 0:
        return np.zeros((0, 2)), np.zeros((0, 3))
    f_img = img_feat[:, rows, cols]  # (c, L)
    best = np.empty(len(sel), dtype=np.int64)
    for s in range(0, len(sel), 4096):  # chunks bound the (M, L) similarity matrix
        sim = pc_feat[:, sel[s:s + 4096]].T @ f_img
        best[s:s + 4096] = sim.argmax(axis=1)
    uv = np.stack((cols[best], rows[best]), axis=1).astype(np.float64)
    return uv, points[sel].astype(np.float64)


def estimate_pose(solver: Any, uv: np.ndarray, xyz: np.ndarray, K_cell: np.ndarray
                  ) -> np.ndarray:
    """``T_cam_pc`` from the solver, NaN when it fails."""
    from ..solvers import CorrespondenceProblem

    if len(uv) < 4:
        return np.full((4, 4), np.nan)
    res = solver(CorrespondenceProblem(uv=uv, xyz=xyz, K=K_cell))
    return res.T_cam_pc if res.success else np.full((4, 4), np.nan)


@torch.no_grad()
def validate(model: torch.nn.Module, loader: Any, device: torch.device, threshold: float = 0.9,
             solver_name: str = "epnp_ransac_paper", max_pairs: int = 0, seed: int = 0,
             cell_convention: str = "centre") -> dict[str, float]:
    """Overlap recall / precision / F2 of cells and points and, with a solver, pose errors
    (paper scheme and all-pairs scheme; ``solver_name`` "" or "none" skips them) over (up to
    ``max_pairs``) pairs of ``loader``."""
    was_training = model.training
    model.eval()
    solver = None
    if solver_name and solver_name != "none":
        from ..solvers import get_solver
        solver = get_solver(solver_name)
    gen = torch.Generator().manual_seed(seed)
    pc_scores, img_scores, T_est, T_gt = [], [], [], []
    seen = 0
    for batch in loader:
        batch = {k: v.to(device) if torch.is_tensor(v) else v for k, v in batch.items()}
        out = model(batch, generator=gen)
        H, W = batch["image"].shape[-2:]
        stride = H // out["img_score"].shape[-2]
        gt = overlap_ground_truth(batch["K"], batch["T_cam_pc"], batch["points"], (H, W),
                                  stride, cell_convention)
        o = {k: v.float().cpu().numpy() for k, v in out.items()}
        g = {k: v.cpu().numpy() for k, v in gt.items()}
        pts = batch["points"].cpu().numpy()
        for b in range(pts.shape[0]):
            if max_pairs and seen >= max_pairs:
                break
            pc_scores.append(overlap_scores(o["pc_score"][b] > threshold, g["in_image"][b]))
            img_scores.append(overlap_scores(o["img_score"][b] > threshold, g["overlap"][b],
                                             n_axes=2))
            if solver is not None:
                uv, xyz = correspondences(o["img_feat"][b], o["img_score"][b], o["pc_feat"][b],
                                          o["pc_score"][b], pts[b], threshold)
                T_est.append(estimate_pose(solver, uv, xyz, g["K_cell"][b]))
                T_gt.append(batch["T_cam_pc"][b].double().cpu().numpy())
            seen += 1
        if max_pairs and seen >= max_pairs:
            break
    model.train(was_training)
    res: dict[str, float] = {"val_pairs": float(seen)}
    for name, scores in (("pc", pc_scores), ("img", img_scores)):
        stacked = {k: np.array([s[k] for s in scores]) for k in ("recall", "precision", "f2")}
        for k, v in mean_overlap_scores(stacked).items():
            res[f"{name}_{k}"] = v
    if solver is not None and T_est:
        err = pose_errors(np.stack(T_est), np.stack(T_gt))
        for prefix, summary in (("paper", summarize_successful(err)),
                                ("all", summarize_all_pairs(err))):
            for k, v in summary.items():  # the scalars (not the confidence intervals)
                if not isinstance(v, list):
                    res[f"{prefix}_{k}"] = float(v)
    return res
