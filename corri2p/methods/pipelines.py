"""Inference pipelines: one pair's network outputs in, a pose and its diagnostics out.

Each pipeline is ``fn(out, ctx, options, rng) -> row`` where ``out`` holds the network outputs of
one pair as numpy arrays, ``ctx`` the pair (``image`` (H, W, 3) uint8, ``K`` (3, 3) of that
image, ``points`` (N, 3), ``pair_id``, ground-truth overlap for the oracle sampler) and ``row``
the predictions-file fields (``corri2p.eval.predictions``): ``T_est`` (NaN when rejected),
``valid``, ``time_solver_s``, ``num_corr``, ``num_inliers``, ``pc_overlap`` (N,), and where the
method has them ``img_overlap`` (h, w), ``corr_point_index`` (M,), ``corr_uv`` (M, 2).

- ``correspondence`` (CorrI2P and the sampler ablations): sample cells and points
  (:mod:`.samplers`), match each selected point to the selected cell of smallest cosine
  distance, solve PnP on (cell coordinates, points, ``scale_intrinsics(K, 1/4)``).
- ``grid_cls`` (DeepI2P Grid Cls. + EPnP): in-frustum points with their predicted grid cell
  centre as pixel, ``scale_intrinsics(K, 1/s)`` (s = 32 at the paper profile), EPnP RANSAC
  500 iterations, 0.6-cell threshold; rejected when under 4 points, on failure, or when
  ``|t| >= 14.14`` m.
- ``inverse_projection`` (DeepI2P 2D / 3D): the frustum probabilities to the inverse camera
  projection solver.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..geometry import scale_intrinsics
from ..solvers import ClassificationProblem, CorrespondenceProblem, get_solver
from .samplers import sample_cells, sample_points

__all__ = ["PIPELINES", "DEFAULT_OPTIONS", "pipeline_options", "run_pipeline",
           "match_nearest", "correspondence_pipeline", "grid_cls_pipeline",
           "inverse_projection_pipeline"]

DEFAULT_OPTIONS: dict[str, dict[str, Any]] = {
    "correspondence": {"img_sampler": "score", "pc_sampler": "score", "threshold": 0.9,
                       "num_pixels": 2048, "num_points": 8192, "sift_conf": {},
                       "iss_conf": {}, "solver": "epnp_ransac_paper", "solver_conf": {},
                       "chunk": 4096},
    "grid_cls": {"frustum_threshold": 0.5, "solver": "epnp_ransac_paper",
                 "solver_conf": {"iterations": 500, "threshold": 0.6}, "min_points": 4,
                 "max_translation": 14.14},
    "inverse_projection": {"frustum_threshold": 0.5, "solver": "inverse_projection_2d",
                           "solver_conf": {}},
}


def pipeline_options(pipeline: str, options: dict[str, Any]) -> dict[str, Any]:
    """The pipeline's defaults overridden by ``options`` (an unknown key raises)."""
    if pipeline not in DEFAULT_OPTIONS:
        raise ValueError(f"unknown pipeline {pipeline!r}; known: {', '.join(PIPELINES)}")
    unknown = set(options) - set(DEFAULT_OPTIONS[pipeline])
    if unknown:
        raise ValueError(f"pipeline {pipeline}: unknown options {sorted(unknown)}")
    return {**DEFAULT_OPTIONS[pipeline], **options}


def _nan_pose() -> np.ndarray:
    return np.full((4, 4), np.nan)


def match_nearest(pc_feat: np.ndarray, img_feat: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Index of the most similar (largest dot product, i.e. smallest cosine distance for unit
    features) image feature of each point feature: pc_feat (c, M), img_feat (c, L) -> (M,)."""
    best = np.empty(pc_feat.shape[1], dtype=np.int64)
    for s in range(0, pc_feat.shape[1], chunk):  # chunks bound the (M, L) similarity matrix
        best[s:s + chunk] = (pc_feat[:, s:s + chunk].T @ img_feat).argmax(axis=1)
    return best


def _seeded(solver_conf: dict, rng: np.random.Generator) -> dict:
    """The solver options with a ``seed`` drawn from the pair's generator (seeded by the pair
    and the method), unless the options fix one: every RANSAC and every restart of the inverse
    projection is a function of (seed, pair, method), whatever ran before it."""
    return {"seed": int(rng.integers(2**31)), **solver_conf}


def _solve(solver, problem) -> tuple[np.ndarray, bool, int, float]:
    res = solver(problem)
    T = res.T_cam_pc if res.success else _nan_pose()
    return T, bool(res.success), int(res.num_inliers), float(res.time_s)


def correspondence_pipeline(out: dict, ctx: dict, opt: dict, rng: np.random.Generator) -> dict:
    """See module doc. ``out``: ``img_feat`` (c, h, w), ``img_score`` (h, w), ``pc_feat``
    (c, N), ``pc_score`` (N,)."""
    c, h, w = out["img_feat"].shape
    H = ctx["image"].shape[0]
    stride = H // h
    sctx = {**ctx, "img_score": out["img_score"], "pc_score": out["pc_score"], "stride": stride}
    cells = sample_cells(opt["img_sampler"], sctx, opt, rng)
    sel = sample_points(opt["pc_sampler"], sctx, opt, rng)
    N = ctx["points"].shape[0]
    pc_overlap = np.zeros(N, np.uint8)
    pc_overlap[sel] = 1
    img_overlap = np.zeros(h * w, np.uint8)
    img_overlap[cells] = 1
    row: dict[str, Any] = {"pc_overlap": pc_overlap, "img_overlap": img_overlap.reshape(h, w),
                           "T_est": _nan_pose(), "valid": False, "time_solver_s": 0.0,
                           "num_corr": 0, "num_inliers": 0,
                           "corr_point_index": np.zeros(0, np.int32),
                           "corr_uv": np.zeros((0, 2), np.float32)}
    if len(cells) == 0 or len(sel) == 0:
        return row
    t0 = time.perf_counter()
    best = cells[match_nearest(out["pc_feat"][:, sel], out["img_feat"].reshape(c, -1)[:, cells],
                               opt["chunk"])]
    uv = np.stack((best % w, best // w), axis=1).astype(np.float64)
    match_s = time.perf_counter() - t0
    row.update(num_corr=len(sel), corr_point_index=sel.astype(np.int32),
               corr_uv=uv.astype(np.float32))
    if len(sel) < 4:
        row["time_solver_s"] = match_s
        return row
    K_cell = scale_intrinsics(ctx["K"], 1.0 / stride)
    solver = get_solver(opt["solver"], **_seeded(opt["solver_conf"], rng))
    T, ok, n_in, t_solve = _solve(solver, CorrespondenceProblem(uv, ctx["points"][sel], K_cell))
    row.update(T_est=T, valid=ok, num_inliers=n_in, time_solver_s=match_s + t_solve)
    return row


def grid_cls_pipeline(out: dict, ctx: dict, opt: dict, rng: np.random.Generator) -> dict:
    """See module doc. ``out``: ``pc_score`` (N,) in-frustum probability, ``grid_logits``
    (h*w, N), ``grid_hw`` (h, w)."""
    h, w = out["grid_hw"]
    H = ctx["image"].shape[0]
    stride = H // h
    inside = out["pc_score"] > opt["frustum_threshold"]
    sel = np.flatnonzero(inside)
    cls = out["grid_logits"][:, sel].argmax(axis=0) if len(sel) else np.zeros(0, np.int64)
    uv = np.stack((cls % w, cls // w), axis=1).astype(np.float64)
    row: dict[str, Any] = {"pc_overlap": inside.astype(np.uint8), "T_est": _nan_pose(),
                           "valid": False, "time_solver_s": 0.0, "num_corr": len(sel),
                           "num_inliers": 0, "corr_point_index": sel.astype(np.int32),
                           "corr_uv": uv.astype(np.float32)}
    if len(sel) < opt["min_points"]:
        return row
    K_grid = scale_intrinsics(ctx["K"], 1.0 / stride)
    solver = get_solver(opt["solver"], **_seeded(opt["solver_conf"], rng))
    T, ok, n_in, t_solve = _solve(solver, CorrespondenceProblem(uv, ctx["points"][sel], K_grid))
    if ok and np.linalg.norm(T[:3, 3]) >= opt["max_translation"]:
        T, ok = _nan_pose(), False
    row.update(T_est=T, valid=ok, num_inliers=n_in, time_solver_s=t_solve)
    return row


def inverse_projection_pipeline(out: dict, ctx: dict, opt: dict, rng: np.random.Generator
                                ) -> dict:
    """See module doc. ``out``: ``pc_score`` (N,) in-frustum probability."""
    H, W = ctx["image"].shape[:2]
    scores = out["pc_score"]
    inside = scores > opt["frustum_threshold"]
    row: dict[str, Any] = {"pc_overlap": inside.astype(np.uint8), "T_est": _nan_pose(),
                           "valid": False, "time_solver_s": 0.0, "num_corr": int(inside.sum()),
                           "num_inliers": 0}
    if not inside.any():
        return row
    solver = get_solver(opt["solver"], **_seeded(opt["solver_conf"], rng))
    problem = ClassificationProblem(ctx["points"], scores, ctx["K"], W, H,
                                    opt["frustum_threshold"])
    T, ok, n_in, t_solve = _solve(solver, problem)
    row.update(T_est=T, valid=ok, num_inliers=n_in, time_solver_s=t_solve)
    return row


PIPELINES: dict[str, Callable] = {
    "correspondence": correspondence_pipeline,
    "grid_cls": grid_cls_pipeline,
    "inverse_projection": inverse_projection_pipeline,
}


def run_pipeline(pipeline: str, out: dict, ctx: dict, options: dict[str, Any],
                 rng: np.random.Generator) -> dict:
    """Run a named pipeline on one pair with its options merged over the defaults."""
    return PIPELINES[pipeline](out, ctx, pipeline_options(pipeline, options), rng)
