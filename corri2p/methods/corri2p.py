"""The CorrI2P family: CorrI2P's network (:mod:`corri2p.models.corri2p`), its descriptor and
detector loss (:func:`corri2p.losses.corri2p_loss`), its validation, and the
``correspondence`` pipeline that CorrI2P, the sampler ablations (Table II), the density
variants (Table III) and the attention ablation (Fig. 7a) share.

``correspondence``: sample cells and points (:mod:`.samplers`), match each selected point to
the selected cell of smallest cosine distance, solve PnP on (cell coordinates, points,
``grid_intrinsics(K, s, cell_convention)``) with ``s`` the output stride (4): cell centres with
``scale_intrinsics(K, 1/s)`` (corrected), or cell corners with ``K / 4`` (official).
Fewer than 4 matches is no pose under both protocols (the official script has no failure path
there: it stops with an error, which here is a failure of the pair).

Protocol ``official`` (:data:`OFFICIAL`): what the official CorrI2P code does wherever it
changes numbers (docs/METHODS.md "Two protocols").

Validation (training): every cell and every point with score > ``val.score_threshold``, the
same one-directional matching, the solver ``val.solver`` (``none`` skips the pose).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from ..errors import Corri2pError
from ..geometry import grid_intrinsics
from ..losses import LossConf, corri2p_loss, overlap_ground_truth
from ..metrics import (
    mean_overlap_scores,
    overlap_scores,
    pose_errors,
    summarize_all_pairs,
    summarize_successful,
)
from ..models import ModelConf, build_model
from ..solvers import CorrespondenceProblem, get_solver
from .family import Family, Pipeline, ProtocolLayer
from .pipelines import (
    check_protocol_options,
    check_solver,
    match_nearest,
    nan_pose,
    seeded,
    solve,
)
from .samplers import IMG_SAMPLERS, PC_SAMPLERS, sample_cells, sample_points

__all__ = ["CorrespondenceOptions", "correspondence_pipeline", "validate_correspondence",
           "OFFICIAL", "FAMILY"]


# the arguments of cv2.SIFT_create and of open3d's compute_iss_keypoints
SIFT_KEYS = ("nfeatures", "nOctaveLayers", "contrastThreshold", "edgeThreshold", "sigma",
             "enable_precise_upscale")
ISS_KEYS = ("salient_radius", "non_max_radius", "gamma_21", "gamma_32", "min_neighbors")


@dataclass
class CorrespondenceOptions:
    img_sampler: str = "score"  # score | random | sift | gt (an oracle, Fig. 7a only)
    pc_sampler: str = "score"  # score | random | iss | gt
    threshold: float = 0.9  # overlap score threshold of the score samplers
    num_pixels: int = 2048  # random cells at the paper's 40 x 128 grid (scaled to the grid)
    num_points: int = 8192  # random points of the paper's 40960 (scaled to the cloud)
    sift_conf: dict[str, Any] = field(default_factory=dict)  # cv2.SIFT_create arguments
    iss_conf: dict[str, Any] = field(default_factory=dict)  # open3d compute_iss_keypoints
    solver: str = "epnp_ransac_paper"
    solver_conf: dict[str, Any] = field(default_factory=dict)
    chunk: int = 4096  # points matched at once (bounds the similarity matrix)
    cell_convention: str = "centre"  # centre | corner (official: cell index with K / 4)
    failure: str = "reject"  # reject | official (the solver's success flag ignored)


def _check(opt: Any) -> None:
    if opt.img_sampler not in IMG_SAMPLERS:
        raise Corri2pError(f"options.img_sampler: unknown sampler {opt.img_sampler!r}; valid: "
                           f"{', '.join(IMG_SAMPLERS)}")
    if opt.pc_sampler not in PC_SAMPLERS:
        raise Corri2pError(f"options.pc_sampler: unknown sampler {opt.pc_sampler!r}; valid: "
                           f"{', '.join(PC_SAMPLERS)}")
    for key, valid in (("sift_conf", SIFT_KEYS), ("iss_conf", ISS_KEYS)):
        bad = sorted(set(opt[key]) - set(valid))
        if bad:
            raise Corri2pError(f"options.{key}.{bad[0]}: unknown option; valid: "
                               f"{', '.join(valid)}")
    check_solver(opt.solver, dict(opt.solver_conf), "correspondence", "options")
    check_protocol_options(opt)


def correspondence_pipeline(out: dict, ctx: dict, opt: dict, rng: np.random.Generator) -> dict:
    """See module doc. ``out``: ``img_feat`` (c, h, w), ``img_score`` (h, w), ``pc_feat``
    (c, N), ``pc_score`` (N,)."""
    c, h, w = out["img_feat"].shape
    H = ctx["image"].shape[0]
    stride = H // h
    sctx = {**ctx, "img_score": out["img_score"], "pc_score": out["pc_score"], "stride": stride}
    if "gt" in (opt["img_sampler"], opt["pc_sampler"]):  # the oracle of Fig. 7a
        sctx["gt_pc_overlap"], sctx["gt_img_overlap"] = ctx["oracle"](stride)
    cells = sample_cells(opt["img_sampler"], sctx, opt, rng)
    sel = sample_points(opt["pc_sampler"], sctx, opt, rng)
    N = ctx["points"].shape[0]
    pc_overlap = np.zeros(N, np.uint8)
    pc_overlap[sel] = 1
    img_overlap = np.zeros(h * w, np.uint8)
    img_overlap[cells] = 1
    row: dict[str, Any] = {"pc_overlap": pc_overlap, "img_overlap": img_overlap.reshape(h, w),
                           "T_est": nan_pose(), "valid": False, "time_solver_s": 0.0,
                           "num_corr": 0, "num_inliers": 0,
                           "corr_point_index": np.zeros(0, np.int32),
                           "corr_uv": np.zeros((0, 2), np.float32), "grid_stride": stride}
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
    K_cell = grid_intrinsics(ctx["K"], stride, opt["cell_convention"])
    solver = get_solver(opt["solver"], **seeded(opt["solver_conf"], rng))
    T, ok, n_in, t_solve = solve(solver, CorrespondenceProblem(uv, ctx["points"][sel], K_cell),
                                 opt["failure"])
    row.update(T_est=T, valid=ok, num_inliers=n_in, time_solver_s=match_s + t_solve)
    return row


def _correspondences(img_feat: np.ndarray, img_score: np.ndarray, pc_feat: np.ndarray,
                     pc_score: np.ndarray, points: np.ndarray, threshold: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """One-directional nearest-cell matches of the confident points of one pair: uv (M, 2)
    cell coordinates (column, row) and xyz (M, 3)."""
    rows, cols = np.nonzero(img_score > threshold)
    sel = np.nonzero(pc_score > threshold)[0]
    if len(rows) == 0 or len(sel) == 0:
        return np.zeros((0, 2)), np.zeros((0, 3))
    best = match_nearest(pc_feat[:, sel], img_feat[:, rows, cols])
    uv = np.stack((cols[best], rows[best]), axis=1).astype(np.float64)
    return uv, points[sel].astype(np.float64)


def _estimate_pose(solver: Any, uv: np.ndarray, xyz: np.ndarray, K_cell: np.ndarray
                   ) -> np.ndarray:
    if len(uv) < 4:
        return nan_pose()
    res = solver(CorrespondenceProblem(uv=uv, xyz=xyz, K=K_cell))
    return res.T_cam_pc if res.success else nan_pose()


@torch.no_grad()
def validate_correspondence(model: torch.nn.Module, loader: Any, device: torch.device,
                            threshold: float = 0.9, solver_name: str = "epnp_ransac_paper",
                            max_pairs: int = 0, seed: int = 0,
                            cell_convention: str = "centre") -> dict[str, float]:
    """Overlap recall / precision / F2 of cells and points and, with a solver, pose errors
    (paper scheme and all-pairs scheme; ``solver_name`` "" or "none" skips them) over (up to
    ``max_pairs``) pairs of ``loader``."""
    was_training = model.training
    model.eval()
    solver = get_solver(solver_name) if solver_name and solver_name != "none" else None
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
                uv, xyz = _correspondences(o["img_feat"][b], o["img_score"][b],
                                           o["pc_feat"][b], o["pc_score"][b], pts[b], threshold)
                T_est.append(_estimate_pose(solver, uv, xyz, g["K_cell"][b]))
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


def _validate(model: torch.nn.Module, loader: Any, device: torch.device, conf: Any
              ) -> dict[str, float]:
    return validate_correspondence(model, loader, device, conf.val.score_threshold,
                                   conf.val.solver, 0, conf.seed, conf.loss.cell_convention)


# CorrI2P scaled for a 2-core CPU run on the embedded synthetic data (80x256 images): ResNet18
# depth at 1/4 width, 64 + 64 nodes, k = 16, channels 16/64/128. Same layout and losses as the
# paper profile, which is ModelConf's defaults (the official code: ResNet34 from scratch, SO-Net
# with 256 + 256 FPS nodes each from 2048 random points, k = 32, channels 64/256/512, softmax
# cross-attention, 64-d descriptors, where the paper text says c = 128).
CPU_MODEL = {"image_hw": [80, 256],
             "image_encoder": {"layers": [2, 2, 2, 2], "width": 16},
             "point_encoder": {"num_node_a": 64, "num_node_b": 64, "k_ab": 16,
                               "channels": [16, 64, 128]},
             "fusion": {"hidden": 64}}

# The official CorrI2P code wherever it changes numbers (docs/METHODS.md "Two protocols"; the
# network keys: corri2p.models.conf.ModelConf): cell-corner labels and pose with K / 4, a fresh
# point subset on every read, He-normal point layers, no bias in the heads' last convolutions, the
# /2 skip resized by nearest neighbour, no bias on the point-to-image attention logits, cluster
# means sum / (count + 1e-5) (an empty cluster at 0), no epsilon in the interpolation weights,
# lr x0.25 after every 5th epoch with 6 epochs at 1e-3 first, batch 20 (paper profile), the
# solver's success flag ignored. Nodes and k as the official code runs: 256 + 256 nodes (its
# KITTI loader hard-codes 256, and the 128 of its options.py crash against them) with the k 16
# of its KITTI options.py, and its nuScenes options' 256 / 256 / 32 (today's setting); at cpu
# k is halved as the cpu profile halves the paper's 32.
OFFICIAL_MODEL = {"point_init": "he_normal", "head_bias": False, "skip_mode": "nearest",
                  "attention_bias": False, "cluster_mean": "official", "interp_eps": 0.0}
OFFICIAL = ProtocolLayer(
    train={"model": OFFICIAL_MODEL,
           "loss": {"cell_convention": "corner"}, "lr_schedule": "official",
           "point_subset": "per_read"},
    profiles={"paper": {"batch_size": 20}},
    datasets={"kitti": {"paper": {"model": {"point_encoder": {"k_ab": 16}}},
                        "cpu": {"model": {"point_encoder": {"k_ab": 8}}}}},
    options={"correspondence": {"cell_convention": "corner", "failure": "official"}},
    doc="the official CorrI2P code",
)

FAMILY = Family(
    name="corri2p",
    description="CorrI2P: overlap-aware 2D-3D descriptors, nearest-descriptor matching, PnP",
    model_conf=ModelConf,
    build=build_model,
    loss=corri2p_loss,
    loss_conf=LossConf,
    validate=_validate,
    pipelines={"correspondence": Pipeline(correspondence_pipeline, CorrespondenceOptions,
                                          _check, "sample, match, PnP")},
    # at cpu: n = 128 samples of each kind per pair (the paper's 512 scaled by the image area)
    profiles={"cpu": {"model": CPU_MODEL, "loss": {"num_samples": 128}}},
    protocols={"official": OFFICIAL},
)
