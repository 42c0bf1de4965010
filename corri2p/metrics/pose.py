"""Pose errors (RTE, RRE), success masks, the two averaging schemes and recall curves.

Which transforms are passed
---------------------------
Every function takes ``T_est`` and ``T_gt`` as **T_cam_pc** (maps points of the stored cloud into
the camera: ``X_cam = R X_pc + t``), estimated and ground truth, shape ``(..., 4, 4)``.

``T_diff = inv(T_est) @ T_gt`` is a pc -> pc transform (pc into the camera with the ground truth,
back into pc with the estimate); it is the identity iff the estimate is exact. Its translation is
``R_est^T (t_gt - t_est)``, so ``RTE = |t_gt - t_est|``: the difference of the ``T_cam_pc``
translations (the paper's ``E_t``), *not* the distance between the two camera centres
``|R_gt^T t_gt - R_est^T t_est|`` that you would get by passing ``T_pc_cam`` by mistake.
RTE is symmetric in (est, gt); RRE (sum of absolute ``'xzy'`` Euler angles of ``R_est^T R_gt``)
is not, since the Euler angles of ``R^T`` are not the negated angles of ``R`` for a rotation about
more than one axis. ``rre_geodesic`` (the rotation angle) is symmetric.

Failures
--------
A missing estimate (``valid`` False, or any non-finite entry in ``T_est``) is a failure in every
denominator: it is never a success, and the all-pairs means use the errors of the identity
estimate in its place (what DeepI2P's Grid Cls. rejection does); ``n_missing`` counts them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from corri2p.geometry import se3_inverse

__all__ = [
    "rte",
    "rre",
    "rre_geodesic",
    "PoseErrors",
    "pose_errors",
    "success_mask",
    "PAPER_THRESHOLDS",
    "ALL_PAIRS_THRESHOLDS",
    "summarize_successful",
    "summarize_all_pairs",
    "recall_curve",
    "registration_recall",
    "bootstrap_ci",
    "RIGID_TOL",
    "pose_defects",
]

RIGID_TOL = 1e-6
"""Largest ``|R^T R - I|`` entry and ``|det R - 1|`` of an accepted rotation (float64 poses
from any solver are far inside it; a scaled, sheared or reflected matrix is far outside)."""


def pose_defects(T: np.ndarray, tol: float = RIGID_TOL) -> np.ndarray:
    """Why each estimate is not a rigid transform: (P,) str, ``""`` for a rigid one.

    A pose is rigid if all 16 entries are finite, the bottom row is exactly ``[0, 0, 0, 1]``,
    ``max |R^T R - I| <= tol`` and ``|det R - 1| <= tol``. Reasons, first failing first:
    ``"not finite"``, ``"bottom row not [0, 0, 0, 1]"``, ``"rotation not orthonormal"``,
    ``"reflection (det R = -1)"``.
    """
    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    out = np.full(len(T), "", dtype=object)
    finite = np.isfinite(T).all(axis=(1, 2))
    out[~finite] = "not finite"
    Tf = np.where(finite[:, None, None], T, np.eye(4))
    bottom = (Tf[:, 3] == np.array([0.0, 0.0, 0.0, 1.0])).all(axis=1)
    out[finite & ~bottom] = "bottom row not [0, 0, 0, 1]"
    R = Tf[:, :3, :3]
    with np.errstate(over="ignore", invalid="ignore"):
        ortho = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2)) <= tol
        det = np.linalg.det(R)
    ok_so_far = finite & bottom
    out[ok_so_far & ~ortho] = "rotation not orthonormal"
    out[ok_so_far & ortho & (np.abs(det - 1.0) > tol)] = "reflection (det R = -1)"
    return out


PAPER_THRESHOLDS = (5.0, 10.0)
"""(max RTE m, max RRE deg) of the paper text: mean +- std over pairs below both."""
ALL_PAIRS_THRESHOLDS = (2.0, 5.0)
"""(max RTE m, max RRE deg) of the official code and later papers: the accuracy."""


def _pair(T_est: np.ndarray, T_gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T_est = np.asarray(T_est, dtype=np.float64)
    T_gt = np.asarray(T_gt, dtype=np.float64)
    if T_est.shape[-2:] != (4, 4) or T_gt.shape[-2:] != (4, 4):
        raise ValueError(f"T_est and T_gt must be (..., 4, 4); got {T_est.shape}, {T_gt.shape}")
    shape = np.broadcast_shapes(T_est.shape, T_gt.shape)
    return np.broadcast_to(T_est, shape), np.broadcast_to(T_gt, shape)


def _diff(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """``inv(T_est) @ T_gt``, (..., 4, 4); NaN where T_est is not finite."""
    T_est, T_gt = _pair(T_est, T_gt)
    with np.errstate(invalid="ignore"):
        return se3_inverse(T_est) @ T_gt


def rte(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """Relative translation error in metres.

    ``RTE = || t(inv(T_est) @ T_gt) || = || t_gt - t_est ||`` for T_cam_pc inputs.

    Args:
        T_est, T_gt: (..., 4, 4) estimated and ground-truth T_cam_pc (broadcast).
    Returns:
        (...,) float64; NaN where T_est is not finite.

    >>> from corri2p.geometry import se3_from_Rt
    >>> float(rte(np.eye(4), se3_from_Rt(np.eye(3), [3.0, 0.0, 4.0])))
    5.0
    """
    return np.linalg.norm(_diff(T_est, T_gt)[..., :3, 3], axis=-1)


def rre(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """Relative rotation error in degrees, as the protocol (and the official code) defines it.

    ``RRE = sum_i |gamma_i|``, ``gamma = Rotation.from_matrix(R(inv(T_est) @ T_gt))
    .as_euler('xzy', degrees=True)``; not the geodesic angle (see :func:`rre_geodesic`).

    Args:
        T_est, T_gt: (..., 4, 4) estimated and ground-truth T_cam_pc (broadcast).
    Returns:
        (...,) float64 in [0, 540); NaN where T_est is not finite.

    >>> from corri2p.geometry import ground_plane_transform
    >>> round(float(rre(np.eye(4), ground_plane_transform(np.radians(30), 0, 0))), 6)
    30.0
    """
    R = _diff(T_est, T_gt)[..., :3, :3]
    out = np.full(R.shape[:-2], np.nan)
    ok = np.isfinite(R).all(axis=(-1, -2))
    if ok.any():
        angles = Rotation.from_matrix(R[ok].reshape(-1, 3, 3)).as_euler("xzy", degrees=True)
        out[ok] = np.abs(angles).sum(axis=-1)
    return out


def rre_geodesic(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """Geodesic rotation error in degrees: ``arccos((tr(R_diff) - 1) / 2)``, R_diff as in RRE.

    Returns (...,) in [0, 180]; NaN where T_est is not finite. Symmetric in (est, gt).
    """
    R = _diff(T_est, T_gt)[..., :3, :3]
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    with np.errstate(invalid="ignore"):
        return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


@dataclass(frozen=True)
class PoseErrors:
    """Per-pair errors with the missing estimates marked.

    rte, rre: (P,) errors; for a missing estimate, the errors of the identity estimate.
    valid: (P,) bool, False for a missing (failed) estimate.
    """

    rte: np.ndarray
    rre: np.ndarray
    valid: np.ndarray

    @property
    def n_pairs(self) -> int:
        return int(self.valid.size)

    @property
    def n_missing(self) -> int:
        return int((~self.valid).sum())


def pose_errors(
    T_est: np.ndarray, T_gt: np.ndarray, valid: np.ndarray | None = None
) -> PoseErrors:
    """RTE and RRE of every pair, flattened to (P,), with failures marked.

    Args:
        T_est, T_gt: (..., 4, 4) T_cam_pc; non-finite T_est means a missing estimate.
        valid: optional (...,) bool; False marks a failed estimate (its T_est is ignored).
    Returns:
        :class:`PoseErrors`; a missing estimate gets the errors of ``T_est = I``.
    """
    T_est, T_gt = _pair(T_est, T_gt)
    T_est = T_est.reshape(-1, 4, 4)
    T_gt = T_gt.reshape(-1, 4, 4)
    ok = np.isfinite(T_est).all(axis=(-1, -2))
    if valid is not None:
        v = np.asarray(valid, dtype=bool).reshape(-1)
        if v.shape != ok.shape:
            raise ValueError(f"valid has {v.size} entries for {ok.size} pairs")
        ok &= v
    T_use = np.where(ok[:, None, None], T_est, np.eye(4))
    return PoseErrors(rte=rte(T_use, T_gt), rre=rre(T_use, T_gt), valid=ok)


def success_mask(
    errors: PoseErrors, max_rte: float, max_rre: float
) -> np.ndarray:
    """(P,) bool: ``valid & (RTE < max_rte) & (RRE < max_rre)`` (strict, as the code)."""
    return errors.valid & (errors.rte < max_rte) & (errors.rre < max_rre)


def _mean_std(x: np.ndarray) -> tuple[float, float]:
    if x.size == 0:
        return float("nan"), float("nan")
    return float(np.mean(x)), float(np.std(x))


def bootstrap_ci(hits: np.ndarray, level: float = 0.95, n_boot: int = 10000, seed: int = 0
                 ) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of a rate ``mean(hits)``.

    ``n_boot`` resamples of the P pairs with replacement (a generator seeded by ``seed``, so
    the interval is a pure function of ``hits``); the interval is the ``(1 - level) / 2`` and
    ``(1 + level) / 2`` quantiles of the resampled rates. For 0/1 hits the rate of a resample
    is ``Binomial(P, k / P) / P`` (k hits), drawn directly in O(n_boot) memory. For 160 pairs
    at a 74 % rate it is about +-7 points wide; two rows whose intervals overlap widely differ
    by sampling noise.
    Returns ``(nan, nan)`` for no pairs.
    """
    hits = np.asarray(hits, dtype=np.float64).reshape(-1)
    if hits.size == 0:
        return float("nan"), float("nan")
    if not np.isin(hits, (0.0, 1.0)).all():
        raise ValueError("bootstrap_ci takes 0/1 hits")
    rates = np.random.default_rng(seed).binomial(hits.size, hits.mean(), n_boot) / hits.size
    lo, hi = np.quantile(rates, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def summarize_successful(
    errors: PoseErrors,
    max_rte: float = PAPER_THRESHOLDS[0],
    max_rre: float = PAPER_THRESHOLDS[1],
) -> dict[str, float]:
    """Paper-text scheme: mean +- std (population std) of RTE and RRE over successful pairs.

    ``success = valid & RTE < max_rte & RRE < max_rre`` (default 5 m, 10 deg);
    ``success_rate = n_success / n_pairs`` with every pair (missing ones too) in the denominator.
    Returns keys rte_mean, rte_std, rre_mean, rre_std, success_rate, success_rate_ci95 (the
    :func:`bootstrap_ci` of the rate, ``[lo, hi]``), n_success, n_pairs, n_missing (means are
    NaN when no pair succeeds).
    """
    ok = success_mask(errors, max_rte, max_rre)
    rte_m, rte_s = _mean_std(errors.rte[ok])
    rre_m, rre_s = _mean_std(errors.rre[ok])
    n = errors.n_pairs
    return {
        "rte_mean": rte_m, "rte_std": rte_s, "rre_mean": rre_m, "rre_std": rre_s,
        "success_rate": float(ok.sum() / n) if n else float("nan"),
        "success_rate_ci95": list(bootstrap_ci(ok)),
        "n_success": int(ok.sum()), "n_pairs": n, "n_missing": errors.n_missing,
    }


def summarize_all_pairs(
    errors: PoseErrors,
    max_rte: float = ALL_PAIRS_THRESHOLDS[0],
    max_rre: float = ALL_PAIRS_THRESHOLDS[1],
) -> dict[str, float]:
    """Official-code scheme: mean +- std over all pairs, plus the accuracy.

    Missing estimates enter the means with the errors of the identity estimate;
    ``accuracy = #(valid & RTE < max_rte & RRE < max_rre) / n_pairs`` (default 2 m, 5 deg).
    Returns keys rte_mean, rte_std, rre_mean, rre_std, accuracy, accuracy_ci95 (the
    :func:`bootstrap_ci`, ``[lo, hi]``), n_success, n_pairs, n_missing.
    """
    ok = success_mask(errors, max_rte, max_rre)
    rte_m, rte_s = _mean_std(errors.rte)
    rre_m, rre_s = _mean_std(errors.rre)
    n = errors.n_pairs
    return {
        "rte_mean": rte_m, "rte_std": rte_s, "rre_mean": rre_m, "rre_std": rre_s,
        "accuracy": float(ok.sum() / n) if n else float("nan"),
        "accuracy_ci95": list(bootstrap_ci(ok)),
        "n_success": int(ok.sum()), "n_pairs": n, "n_missing": errors.n_missing,
    }


def recall_curve(
    values: np.ndarray, thresholds: np.ndarray, valid: np.ndarray | None = None
) -> np.ndarray:
    """Fraction of all pairs with ``valid & value < threshold``, for each threshold.

    Args:
        values: (P,) errors; thresholds: (T,); valid: optional (P,) bool.
    Returns:
        (T,) recall in [0, 1], non-decreasing in the threshold.
    """
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    thresholds = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    ok = np.ones(values.shape, bool) if valid is None else np.asarray(valid, bool).reshape(-1)
    if values.size == 0:
        return np.full(thresholds.shape, np.nan)
    with np.errstate(invalid="ignore"):
        hit = ok[None, :] & (values[None, :] < thresholds[:, None])
    return hit.mean(axis=1)


def registration_recall(
    errors: PoseErrors,
    rte_thresholds: np.ndarray | None = None,
    rre_thresholds: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Registration recall curves (paper Fig. 6): recall over RTE and over RRE thresholds.

    ``recall_rte[k] = #(valid & RTE < rte_thresholds[k]) / n_pairs`` (likewise RRE), each
    curve with the other error unconstrained. Defaults: RTE 0..10 m and RRE 0..20 deg, 41 steps.
    Returns keys rte_thresholds, recall_rte, rre_thresholds, recall_rre.
    """
    rte_t = np.linspace(0, 10, 41) if rte_thresholds is None else np.asarray(rte_thresholds)
    rre_t = np.linspace(0, 20, 41) if rre_thresholds is None else np.asarray(rre_thresholds)
    return {
        "rte_thresholds": rte_t,
        "recall_rte": recall_curve(errors.rte, rte_t, errors.valid),
        "rre_thresholds": rre_t,
        "recall_rre": recall_curve(errors.rre, rre_t, errors.valid),
    }
