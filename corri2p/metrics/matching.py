"""Feature-matching recall (paper Eqs. 12-13): pair recall R_pair and fragment recall R_frag.

For pair ``s`` with correspondences ``(p_{p(i)}, P_i)``, ``i in O_P^s`` (pixel of the matched
cell, point in the pc frame), the inlier ratio at distance ``tau1`` (pixels of the grid of K) is
``r_s(tau1) = (1/|O_P^s|) sum_i 1(|| p_{p(i)} - pi(T_gt P_i) || < tau1)``. Then
``R_pair(tau1) = (1/M) sum_s r_s(tau1)`` and
``R_frag(tau1, tau2) = (1/M) sum_s 1(r_s(tau1) > tau2)``.
A pair without correspondences has ``r_s = 0`` (it stays in the denominator M); a point behind
the camera under the ground truth is never correct.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from corri2p.geometry import project, transform_points

__all__ = ["reprojection_errors", "inlier_ratios", "matching_recall"]


def reprojection_errors(
    uv: np.ndarray, points_pc: np.ndarray, T_cam_pc_gt: np.ndarray, K: np.ndarray
) -> np.ndarray:
    """``|| uv_i - pi(K, T_gt P_i) ||`` in pixels, (M,); ``inf`` where the point has z <= 0.

    Args: uv (M, 2) matched pixels; points_pc (M, 3); T_cam_pc_gt (4, 4); K (3, 3).
    """
    uv = np.asarray(uv, dtype=np.float64)
    points_pc = np.asarray(points_pc, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or points_pc.shape != (uv.shape[0], 3):
        raise ValueError(f"uv must be (M, 2) and points_pc (M, 3); got {uv.shape}, "
                         f"{points_pc.shape}")
    uv_gt, z = project(K, transform_points(T_cam_pc_gt, points_pc))
    with np.errstate(invalid="ignore"):
        err = np.linalg.norm(uv - uv_gt, axis=-1)
    return np.where(z > 0, err, np.inf)


def inlier_ratios(errors: Sequence[np.ndarray], tau1: np.ndarray) -> np.ndarray:
    """Inlier ratio ``r_s(tau1)`` of each pair, (M, T1); 0 for a pair without matches.

    Args: errors: M arrays of per-correspondence reprojection errors; tau1: (T1,) pixels.
    """
    tau1 = np.atleast_1d(np.asarray(tau1, dtype=np.float64))
    out = np.zeros((len(errors), tau1.size))
    for s, e in enumerate(errors):
        e = np.asarray(e, dtype=np.float64).reshape(-1)
        if e.size:
            out[s] = (e[None, :] < tau1[:, None]).mean(axis=1)
    return out


def matching_recall(
    errors: Sequence[np.ndarray], tau1: np.ndarray, tau2: np.ndarray
) -> dict[str, np.ndarray]:
    """R_pair over tau1 and R_frag over (tau1, tau2) (paper Eqs. 12-13).

    Returns: tau1 (T1,), tau2 (T2,), r_pair (T1,), r_frag (T1, T2).
    """
    tau1 = np.atleast_1d(np.asarray(tau1, dtype=np.float64))
    tau2 = np.atleast_1d(np.asarray(tau2, dtype=np.float64))
    r = inlier_ratios(errors, tau1)
    if r.shape[0] == 0:
        nan1, nan2 = np.full(tau1.size, np.nan), np.full((tau1.size, tau2.size), np.nan)
        return {"tau1": tau1, "tau2": tau2, "r_pair": nan1, "r_frag": nan2}
    r_frag = (r[:, :, None] > tau2[None, None, :]).mean(axis=0)
    return {"tau1": tau1, "tau2": tau2, "r_pair": r.mean(axis=0), "r_frag": r_frag}
