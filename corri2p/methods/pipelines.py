"""What the pipelines of every family share: the rejected pose, nearest-feature matching,
per-pair solver seeds, running a solver, and the check of a solver option set.

A pipeline is ``run(out, ctx, options, rng) -> row`` (:mod:`corri2p.methods.predict`): ``out``
holds the network outputs of one pair as numpy arrays, ``ctx`` the pair, ``row`` the
predictions-file fields (``corri2p.eval.predictions``): ``T_est`` (NaN when rejected),
``valid``, ``time_solver_s``, ``num_corr``, ``num_inliers``, ``pc_overlap`` (N,), and where the
method has them ``img_overlap`` (h, w), ``corr_point_index`` (M,), ``corr_uv`` (M, 2) with
``grid_stride`` (the stride of their grid).

Two protocol options every shipped PnP pipeline has (docs/METHODS.md "Two protocols"):

- ``cell_convention``: how a grid cell becomes a pixel for PnP. ``centre`` (corrected): cell
  (i, j) is its centre, with ``K_cell = scale_intrinsics(K, 1/s)``; ``corner`` (official): the
  integer cell index with ``K / s`` (rows 0 and 1 of K divided by s), i.e. the cell's top-left
  corner, a bias of half a cell (s/2 input pixels) in u and v.
- ``failure``: ``reject`` (corrected): a solver failure is no pose (NaN); ``official``: the
  identity, an estimate that counts. The official CorrI2P script ignores the success flag of
  ``cv2.solvePnPRansac``, whose rvec / tvec after a failure are output arrays it never wrote
  (uninitialised memory: zeros, or 1e243 on another call), so its pose there is arbitrary; the
  identity is that, deterministic (zero rvec and tvec). DeepI2P's Grid Cls. script rejects to
  the identity itself. Under 4 correspondences the official CorrI2P script stops with an
  error; here that pair has no pose under both protocols.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import Corri2pError
from ..geometry import CELL_CONVENTIONS
from ..solvers import solver_class

__all__ = ["CELL_CONVENTIONS", "FAILURES", "nan_pose", "match_nearest", "seeded",
           "solve", "check_solver", "check_protocol_options"]

FAILURES = ("reject", "official")


def nan_pose() -> np.ndarray:
    return np.full((4, 4), np.nan)


def match_nearest(pc_feat: np.ndarray, img_feat: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Index of the most similar (largest dot product, i.e. smallest cosine distance for unit
    features) image feature of each point feature: pc_feat (c, M), img_feat (c, L) -> (M,)."""
    best = np.empty(pc_feat.shape[1], dtype=np.int64)
    for s in range(0, pc_feat.shape[1], chunk):  # chunks bound the (M, L) similarity matrix
        best[s:s + chunk] = (pc_feat[:, s:s + chunk].T @ img_feat).argmax(axis=1)
    return best


def seeded(solver_conf: dict, rng: np.random.Generator) -> dict:
    """The solver options with a ``seed`` drawn from the pair's generator (seeded by the pair
    and the method), unless the options fix one: every RANSAC and every restart of the inverse
    projection is a function of (seed, pair, method), whatever ran before it."""
    return {"seed": int(rng.integers(2**31)), **solver_conf}


def solve(solver, problem, failure: str = "reject") -> tuple[np.ndarray, bool, int, float]:
    """``(T_est, valid, num_inliers, time_s)`` of a solver on a problem; when it fails, no pose
    (NaN, ``failure="reject"``) or the identity counted as an estimate (``"official"``, see
    module doc)."""
    res = solver(problem)
    if res.success:
        return res.T_cam_pc, True, int(res.num_inliers), float(res.time_s)
    if failure == "official":
        return np.eye(4), True, 0, float(res.time_s)
    return nan_pose(), False, int(res.num_inliers), float(res.time_s)


def check_protocol_options(opt: Any) -> None:
    """Raise on a bad ``cell_convention`` or ``failure`` option (one line, the valid ones)."""
    for key, valid in (("cell_convention", CELL_CONVENTIONS), ("failure", FAILURES)):
        if opt[key] not in valid:
            raise Corri2pError(f"options.{key}: unknown value {opt[key]!r}; valid: "
                               f"{', '.join(valid)}")


def check_solver(name: str, solver_conf: dict[str, Any], kind: str, where: str) -> None:
    """Raise when ``name`` is no registered solver of ``kind`` or ``solver_conf`` has a key the
    solver does not know (one line naming the key and the valid ones)."""
    try:
        cls = solver_class(name)
    except KeyError as e:
        raise Corri2pError(f"{where}.solver: {e.args[0]}") from None
    if cls.kind != kind:
        raise Corri2pError(f"{where}.solver: {name} solves {cls.kind} problems, this pipeline "
                           f"gives {kind} problems")
    bad = sorted(set(solver_conf) - set(cls.default_conf) - {"seed"})
    if bad:
        raise Corri2pError(f"{where}.solver_conf.{bad[0]}: unknown option of solver {name}; "
                           f"valid: {', '.join(sorted(cls.default_conf))}")
