"""Overlap detection scores (paper Table V): recall, precision and F2 for points and pixels.

Per pair, with ``TP = #(pred & gt)``:
``recall = TP / #gt``, ``precision = TP / #pred``,
``F_beta = (1 + beta^2) P R / (beta^2 P + R)`` with ``beta = 2`` (recall weighted higher).
A ratio with a zero denominator is NaN for that pair and the aggregate is the mean over the
pairs where it is defined (``np.nanmean``); F2 is 0 when P = R = 0.
"""

from __future__ import annotations

import numpy as np

from corri2p.geometry import in_image_mask, project, transform_points

__all__ = [
    "overlap_scores",
    "point_overlap_scores",
    "pixel_overlap_scores",
    "mean_overlap_scores",
    "gt_point_overlap",
    "gt_pixel_overlap",
]


def overlap_scores(
    pred: np.ndarray, gt: np.ndarray, n_axes: int = 1, beta: float = 2.0
) -> dict[str, np.ndarray]:
    """Recall, precision and F_beta of boolean masks, reduced over their last ``n_axes`` axes.

    Args:
        pred, gt: (..., *item_shape) bool masks (broadcast), item_shape of ``n_axes`` axes.
    Returns:
        dict of (...,) float64 arrays: recall, precision, f2 (key ``f2`` whatever beta is),
        plus tp, n_pred, n_gt counts.
    """
    pred = np.asarray(pred, dtype=bool)
    gt = np.asarray(gt, dtype=bool)
    pred, gt = np.broadcast_arrays(pred, gt)
    axes = tuple(range(-n_axes, 0))
    tp = (pred & gt).sum(axis=axes).astype(np.float64)
    n_pred = pred.sum(axis=axes).astype(np.float64)
    n_gt = gt.sum(axis=axes).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        recall = np.where(n_gt > 0, tp / n_gt, np.nan)
        precision = np.where(n_pred > 0, tp / n_pred, np.nan)
        b2 = beta * beta
        den = b2 * precision + recall
        f = np.where(den > 0, (1 + b2) * precision * recall / den, 0.0)
        f = np.where(np.isnan(den), np.nan, f)
    return {"recall": recall, "precision": precision, "f2": f,
            "tp": tp, "n_pred": n_pred, "n_gt": n_gt}


def point_overlap_scores(pred_pc: np.ndarray, gt_pc: np.ndarray) -> dict[str, np.ndarray]:
    """Point overlap scores: ``pred_pc``, ``gt_pc`` (..., N) bool (in-image points)."""
    return overlap_scores(pred_pc, gt_pc, n_axes=1)


def pixel_overlap_scores(pred_img: np.ndarray, gt_img: np.ndarray) -> dict[str, np.ndarray]:
    """Pixel (cell) overlap scores: ``pred_img``, ``gt_img`` (..., H, W) bool."""
    return overlap_scores(pred_img, gt_img, n_axes=2)


def mean_overlap_scores(scores: dict[str, np.ndarray]) -> dict[str, float]:
    """Mean of per-pair recall, precision, F2 over the pairs where each is defined."""
    out = {}
    for k in ("recall", "precision", "f2"):
        v = np.asarray(scores[k], dtype=np.float64).reshape(-1)
        out[k] = float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
    return out


def gt_point_overlap(
    points_pc: np.ndarray, T_cam_pc: np.ndarray, K: np.ndarray, width: int, height: int
) -> np.ndarray:
    """Ground-truth in-image points: z > 0 and projection inside the W x H grid of ``K``.

    Args: points_pc (..., N, 3); T_cam_pc (..., 4, 4); K (3, 3) of the grid.
    Returns: (..., N) bool. No occlusion test (protocol).
    """
    uv, z = project(K, transform_points(T_cam_pc, points_pc))
    return in_image_mask(uv, z, width, height)


def gt_pixel_overlap(
    points_pc: np.ndarray, T_cam_pc: np.ndarray, K: np.ndarray, width: int, height: int
) -> np.ndarray:
    """Ground-truth overlap cells: (H, W) bool, True where at least one in-image point falls.

    A point at ``(u, v)`` falls in cell ``(round(u), round(v))`` (cell centres at integers).
    Single pair: points_pc (N, 3), T_cam_pc (4, 4).
    """
    uv, z = project(K, transform_points(T_cam_pc, points_pc))
    m = in_image_mask(uv, z, width, height)
    out = np.zeros((height, width), dtype=bool)
    ij = np.floor(uv[m] + 0.5).astype(np.int64)
    out[np.clip(ij[:, 1], 0, height - 1), np.clip(ij[:, 0], 0, width - 1)] = True
    return out
