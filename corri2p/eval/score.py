"""Pass two: score a predictions file against the frozen test pairs, from predictions only.

Every test pair is scored; a test pair without a prediction (or with a NaN / invalid estimate)
is a failure in every denominator (so is an all-zero matrix, a common "no estimate"
placeholder). An estimate that is not a rigid transform
(:func:`corri2p.metrics.pose_defects`: scaled, sheared, reflected, a wrong bottom row, not
finite) is a failure too, counted by reason in ``summary["malformed_poses"]``; a file whose
every estimate is malformed is refused. Predictions for pair ids that are not in the test file
are an error (a predictions file of another test set); so is a test file whose recorded
``test_set`` attribute disagrees with its pairs and poses (changed after the prep). Grid
fields are scored on the grid of their ``grid_stride``, which must tile the test image, match
``img_overlap``'s shape, and hold every ``corr_uv`` (a file cannot claim a coarser grid than
its coordinates are on).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import metrics
from ..data.pairs import PairFile
from ..errors import InputError
from ..geometry import scale_intrinsics
from .predictions import Predictions, checked_test_set, limits_of, read_predictions

__all__ = ["Scores", "score_predictions", "score_file", "TAU1", "TAU2"]

TAU1 = np.linspace(0.0, 5.0, 21)  # inlier distance, pixels of the output grid
TAU2 = np.linspace(0.0, 0.5, 21)  # inlier ratio
TAU1_AT = 1.0  # the tau1 of the R_frag-over-tau2 curve
TAU2_AT = 0.1  # the tau2 of the R_frag-over-tau1 curve (the 3DMatch convention: 5%; see docs)


@dataclass
class Scores:
    """Everything pass two computes for one method."""

    per_pair: pd.DataFrame
    summary: dict[str, Any]
    curves: dict[str, np.ndarray] = field(default_factory=dict)


def _nearest(grid: np.ndarray, value: float) -> int:
    return int(np.argmin(np.abs(grid - value)))


@np.errstate(over="ignore", invalid="ignore")  # wild estimates give inf errors, not warnings
def score_predictions(pred: Predictions, test_file: str | Path,
                      max_pairs: int | None = None) -> Scores:
    """Score ``pred`` against ``test_file`` (its first ``max_pairs`` pairs only, when given:
    a run that predicted only those); see the module docstring."""
    test_file = Path(test_file)
    with PairFile(test_file) as f:
        checked_test_set(test_file)  # its content is what was prepared
        ids = f.pair_ids[:max_pairs] if max_pairs else f.pair_ids
        T_gt = f.field("T_cam_pc")[:len(ids)]
        image_hw = tuple(f.field("image").shape[1:3])
        where = pred.index()
        unknown = set(pred.pair_id) - set(ids)
        if unknown:
            where = f"the first {max_pairs} test pairs" if max_pairs else "test pairs of this file"
            raise InputError(test_file, f"{len(unknown)} predicted pair ids are not {where} "
                                        f"(e.g. {sorted(unknown)[0]!r})")
        M = len(ids)
        rows = np.array([where.get(p, -1) for p in ids])
        have = rows >= 0
        T_est = np.full((M, 4, 4), np.nan)
        T_est[have] = pred.T_est[rows[have]]
        valid = np.zeros(M, bool)
        valid[have] = pred.valid[rows[have]]
        placeholder = (T_est == 0).all(axis=(1, 2))  # an all-zero matrix: "no estimate"
        valid &= ~placeholder
        defects = np.full(M, "", dtype=object)
        defects[valid] = metrics.pose_defects(T_est[valid])
        malformed = valid & (defects != "")
        if malformed.any() and malformed.sum() == valid.sum():
            raise InputError(pred.path, f"every estimate is malformed ({defects[malformed][0]}, "
                                        f"first: {ids[int(np.flatnonzero(malformed)[0])]}): "
                                        "T_est must be rigid transforms T_cam_pc")
        valid &= ~malformed
        errors = metrics.pose_errors(T_est, T_gt, valid)
        per_pair = pd.DataFrame({
            "pair_id": ids,
            "predicted": have,
            "valid": errors.valid,
            "rte_m": errors.rte,
            "rre_deg": errors.rre,
            "pose_defect": defects,
            "rre_geodesic_deg": metrics.rre_geodesic(np.where(errors.valid[:, None, None], T_est,
                                                              np.eye(4)), T_gt),
        })
        per_pair["success_5m_10deg"] = metrics.success_mask(errors, *metrics.PAPER_THRESHOLDS)
        per_pair["success_2m_5deg"] = metrics.success_mask(errors, *metrics.ALL_PAIRS_THRESHOLDS)
        for name in ("time_net_s", "time_solver_s", "num_corr", "num_inliers"):
            if name in pred.extra:
                col = np.full(M, np.nan)
                col[have] = pred.extra[name][rows[have]]
                per_pair[name] = col

        paper = metrics.summarize_successful(errors)
        allp = metrics.summarize_all_pairs(errors)
        summary: dict[str, Any] = {
            "n_pairs": M,
            "n_predicted": int(have.sum()),
            "n_missing": errors.n_missing,
            "malformed_poses": {str(r): int((defects[malformed] == r).sum())
                                for r in sorted(set(defects[malformed]))},
            "paper": paper,
            "all_pairs": allp,
            "rre_geodesic_mean": float(per_pair["rre_geodesic_deg"].mean()),
            # medians over all pairs: readable where a few wild estimates dominate the means
            "rte_median": float(np.median(errors.rte)) if M else float("nan"),
            "rre_median": float(np.median(errors.rre)) if M else float("nan"),
        }
        for name in ("time_net_s", "time_solver_s"):
            if name in per_pair:
                summary[name] = float(np.nanmean(per_pair[name])) if have.any() else float("nan")
        curves = {f"reg_{k}": v for k, v in metrics.registration_recall(errors).items()}

        stride = pred.attrs.get("grid_stride")
        need_points = any(k in pred.extra for k in ("pc_overlap", "img_overlap", "corr_uv"))
        if need_points:
            _overlap_and_matching(f, _pair_memo(test_file), pred, rows, have, image_hw, stride,
                                  summary, curves, per_pair)
    return Scores(per_pair, summary, curves)


# What scoring reads of the test pairs and derives from them alone (points, K, T_cam_pc, the
# ground-truth overlaps), kept for the last test file scored: a run scores every method
# against one test file, and loading the pairs and their overlaps again for each method was
# most of pass two's time. Keyed by the file's path, inode, size and mtime; the arrays are
# read-only.
_MEMO: dict[str, Any] = {"key": None, "items": {}}


def _pair_memo(test_file: Path) -> dict[Any, Any]:
    st = test_file.stat()
    key = (str(test_file.resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    if _MEMO["key"] != key:
        _MEMO["key"], _MEMO["items"] = key, {}
    return _MEMO["items"]


def _memo(items: dict[Any, Any], key: tuple, make: Any, *args: Any) -> Any:
    """``items[key]``, made as ``make(*args)`` (its arrays read-only) when missing."""
    if key not in items:
        value = make(*args)
        for v in value.values() if isinstance(value, dict) else (value,):
            if isinstance(v, np.ndarray):
                v.setflags(write=False)
        items[key] = value
    return items[key]


def _stored_pair(f: PairFile, i: int) -> dict[str, Any]:
    pair = f[i]
    return {"pair_id": pair["pair_id"], "K": np.array(pair["K"]),
            "T_cam_pc": np.array(pair["T_cam_pc"]),
            "points": pair["points"].astype(np.float64)}


def _overlap_and_matching(f: PairFile, memo: dict[Any, Any], pred: Predictions,
                          rows: np.ndarray, have: np.ndarray, image_hw: tuple[int, int],
                          stride: int, summary: dict[str, Any], curves: dict[str, np.ndarray],
                          per_pair: pd.DataFrame) -> None:
    H, W = image_hw
    if "img_overlap" in pred.extra or "corr_uv" in pred.extra:
        if H % stride or W % stride:
            raise InputError(pred.path, f"grid_stride={stride} does not tile the {W}x{H} test "
                                        "images")
    else:
        stride = stride or 1  # only point fields: no grid is used
    h, w = H // stride, W // stride
    if "img_overlap" in pred.extra and pred.extra["img_overlap"].shape[1:] != (h, w):
        raise InputError(pred.path, f"img_overlap is on a {pred.extra['img_overlap'].shape[2]}x"
                                    f"{pred.extra['img_overlap'].shape[1]} grid, but "
                                    f"grid_stride={stride} gives {w}x{h} on these test images")
    pc_scores, img_scores, match_errors = [], [], []
    for i in range(len(rows)):
        pair = _memo(memo, ("pair", i), _stored_pair, f, i)
        K_grid = scale_intrinsics(pair["K"], 1.0 / stride)
        pts = pair["points"]
        r = rows[i]
        if "pc_overlap" in pred.extra:
            gt_pc = _memo(memo, ("pc", i, W, H), metrics.gt_point_overlap, pts,
                          pair["T_cam_pc"], pair["K"], W, H)
            pr = pred.extra["pc_overlap"][r].astype(bool) if have[i] else np.zeros_like(gt_pc)
            if pr.shape != gt_pc.shape:
                raise InputError(pred.path, f"pc_overlap of {pair['pair_id']} has {pr.size} "
                                            f"flags for {gt_pc.size} points")
            pc_scores.append(metrics.point_overlap_scores(pr, gt_pc))
        if "img_overlap" in pred.extra:
            gt_img = _memo(memo, ("img", i, stride, w, h), metrics.gt_pixel_overlap, pts,
                           pair["T_cam_pc"], K_grid, w, h)
            pr = pred.extra["img_overlap"][r].astype(bool) if have[i] else np.zeros_like(gt_img)
            if pr.shape != gt_img.shape:
                raise InputError(pred.path, f"img_overlap has shape {pr.shape}, "
                                            f"grid is {gt_img.shape}")
            img_scores.append(metrics.pixel_overlap_scores(pr, gt_img))
        if "corr_uv" in pred.extra:
            if have[i]:
                idx = pred.extra["corr_point_index"][r].astype(np.int64)
                uv = pred.extra["corr_uv"][r].reshape(-1, 2)
                if idx.size and idx.max() >= len(pts):
                    raise InputError(pred.path, f"corr_point_index of {pair['pair_id']} reaches "
                                                f"{idx.max()}, the pair has {len(pts)} points")
                if uv.size and ((uv < -0.5).any() or (uv[:, 0] >= w - 0.5).any()
                                or (uv[:, 1] >= h - 0.5).any()):
                    raise InputError(pred.path, f"corr_uv of {pair['pair_id']} lies outside the "
                                                f"{w}x{h} grid of grid_stride={stride}: the "
                                                "matches are not on the grid the file claims")
                match_errors.append(metrics.reprojection_errors(uv, pts[idx], pair["T_cam_pc"],
                                                                K_grid))
            else:
                match_errors.append(np.zeros(0))
    for name, scores in (("pc", pc_scores), ("img", img_scores)):
        if scores:
            stacked = {k: np.array([s[k] for s in scores]) for k in ("recall", "precision", "f2")}
            summary[f"overlap_{name}"] = metrics.mean_overlap_scores(stacked)
            for k, v in stacked.items():
                per_pair[f"overlap_{name}_{k}"] = v
    if match_errors:
        mr = metrics.matching_recall(match_errors, TAU1, TAU2)
        curves.update({f"match_{k}": v for k, v in mr.items()})
        summary["matching"] = {
            "r_pair_at_tau1": float(mr["r_pair"][_nearest(TAU1, TAU1_AT)]),
            "r_frag_at_tau1_tau2": float(mr["r_frag"][_nearest(TAU1, TAU1_AT),
                                                      _nearest(TAU2, TAU2_AT)]),
            "tau1": TAU1_AT, "tau2": TAU2_AT,
        }
        per_pair["inlier_ratio_tau1"] = metrics.inlier_ratios(match_errors, [TAU1_AT])[:, 0]


def score_file(predictions: str | Path, test_file: str | Path) -> Scores:
    """Read a predictions file (bounded by the test set, :func:`limits_of`) and score it
    against a test pair file."""
    return score_predictions(read_predictions(predictions, limits_of(test_file)), test_file)
