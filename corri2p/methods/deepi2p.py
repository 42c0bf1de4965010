"""The DeepI2P family: DeepI2P's frustum and grid classifier (:mod:`corri2p.models.deepi2p`),
its labels, focal + cross-entropy loss and validation, and two pipelines:

- ``grid_cls`` (Grid Cls. + EPnP): in-frustum points with their predicted grid cell as pixel,
  ``grid_intrinsics(K, s, cell_convention)`` (s the grid cell size: 32 at the paper profile;
  the cell centre with ``scale_intrinsics(K, 1/s)``, or officially its corner with ``K / s``),
  EPnP RANSAC 500 iterations, 0.6-cell threshold; rejected when under 4 points, on failure, or when
  ``|t| >= 14.14`` m (a rejected pose is no pose, or officially the identity);
- ``inverse_projection`` (DeepI2P 2D / 3D): the frustum probabilities to the inverse camera
  projection solver.

Labels (input-image resolution, pixel-centre convention): a point is in the frustum when
``z > 0`` and its projection ``(u, v)`` lies in ``[-0.5, W - 0.5) x [-0.5, H - 0.5)``; its grid
class is ``row * w + col`` with ``col = floor((u + 0.5) / s)``, ``row = floor((v + 0.5) / s)``,
``s`` the grid cell size (``model.stride``) and ``w = W / s``; this is
:func:`corri2p.losses.overlap_ground_truth` at stride ``s``.

Loss: ``L = 50 FL(frustum) + CE(grid | in-frustum points)`` with the focal loss
``FL = -alpha_t (1 - p_t)^gamma log p_t`` (alpha 0.5, gamma 2), both means over points.
Training: Adam 1e-3 halved every 20 of the 25 paper epochs (every 8 of 10 at ``cpu``).

Protocol ``official`` (:data:`OFFICIAL`): DeepI2P's own setting (20480 points, 128 + 128
nodes, k 16, its per-point head with dropout 0.5), the official code's cell corners, a fresh
point subset on every read, He-normal point layers and the identity for a rejected Grid Cls.
pose (docs/METHODS.md "Two protocols").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from ..errors import Corri2pError
from ..geometry import grid_intrinsics
from ..losses import LossConf, overlap_ground_truth
from ..metrics import mean_overlap_scores, overlap_scores
from ..models import FusionConf, ModelConf, build_model
from ..solvers import ClassificationProblem, CorrespondenceProblem, get_solver
from .corri2p import CPU_MODEL
from .family import Family, Pipeline, ProtocolLayer
from .pipelines import check_protocol_options, check_solver, nan_pose, seeded, solve

__all__ = ["FOCAL_ALPHA", "FOCAL_GAMMA", "FOCAL_WEIGHT", "DeepI2PModelConf", "GridClsOptions",
           "InverseProjectionOptions", "deepi2p_labels", "focal_loss", "deepi2p_loss",
           "validate_deepi2p", "grid_cls_pipeline", "inverse_projection_pipeline", "OFFICIAL",
           "FAMILY"]

FOCAL_ALPHA = 0.5
FOCAL_GAMMA = 2.0
FOCAL_WEIGHT = 50.0


def deepi2p_labels(K: torch.Tensor, T_cam_pc: torch.Tensor, points: torch.Tensor,
                   image_hw: tuple[int, int], stride: int, convention: str = "centre"
                   ) -> dict[str, torch.Tensor]:
    """Frustum and grid labels (see module doc; ``convention`` ``corner``: the official
    ``col = floor(u / s)``, ``row = floor(v / s)``).

    Args: K (B, 3, 3) of the H x W input image; T_cam_pc (B, 4, 4); points (B, N, 3).
    Returns: ``in_image`` (B, N) bool, ``cell`` (B, N) long (-1 outside), ``K_cell`` (B, 3, 3)
    the grid intrinsics (``scale_intrinsics(K, 1/stride)``, or ``K / stride`` for corner).
    """
    gt = overlap_ground_truth(K, T_cam_pc, points, image_hw, stride, convention)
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
    lab = deepi2p_labels(batch["K"], batch["T_cam_pc"], batch["points"], (H, W), stride,
                         str(getattr(conf, "cell_convention", "centre")))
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
                     max_pairs: int = 0, seed: int = 0, cell_convention: str = "centre"
                     ) -> dict[str, float]:
    """Frustum overlap recall / precision / F2 (predicted in: softmax > 0.5) and grid accuracy
    on the in-frustum points over (up to ``max_pairs``) pairs."""
    was_training = model.training
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    scores, hits, total, seen = [], 0, 0, 0
    for batch in loader:
        batch = {k: v.to(device) if torch.is_tensor(v) else v for k, v in batch.items()}
        out = model(batch, generator=gen)
        H, W = batch["image"].shape[-2:]
        stride = _stride_of(H, W, out["grid_logits"].shape[1])
        lab = deepi2p_labels(batch["K"], batch["T_cam_pc"], batch["points"], (H, W), stride,
                             cell_convention)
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



@dataclass
class DeepI2PModelConf(ModelConf):
    """CorrI2P's encoders (ResNet34 from scratch: DeepI2P's ImageNet weights are not
    reachable) with mean attention and a grid classifier of ``stride`` x ``stride``-pixel cells
    (5 x 16 = 80 classes at 160x512)."""

    name: str = "deepi2p"
    stride: int = 32  # the grid cell size
    fusion: FusionConf = field(default_factory=lambda: FusionConf(mode="mean"))


@dataclass
class GridClsOptions:
    frustum_threshold: float = 0.5
    solver: str = "epnp_ransac_paper"
    solver_conf: dict[str, Any] = field(
        default_factory=lambda: {"iterations": 500, "threshold": 0.6})
    min_points: int = 4
    max_translation: float = 14.14  # m: a farther estimate is rejected (official code)
    cell_convention: str = "centre"  # centre | corner (official: cell index with K / s)
    failure: str = "reject"  # reject (no pose) | official (a rejected pose is the identity)


@dataclass
class InverseProjectionOptions:
    frustum_threshold: float = 0.5
    solver: str = "inverse_projection_2d"  # or inverse_projection_3d
    solver_conf: dict[str, Any] = field(default_factory=dict)


def grid_cls_pipeline(out: dict, ctx: dict, opt: dict, rng: np.random.Generator) -> dict:
    """See module doc. ``out``: ``pc_score`` (N,) in-frustum probability, ``grid_logits``
    (h*w, N)."""
    H, W = ctx["image"].shape[:2]
    stride = _stride_of(H, W, out["grid_logits"].shape[0])
    w = W // stride
    inside = out["pc_score"] > opt["frustum_threshold"]
    sel = np.flatnonzero(inside)
    cls = out["grid_logits"][:, sel].argmax(axis=0) if len(sel) else np.zeros(0, np.int64)
    uv = np.stack((cls % w, cls // w), axis=1).astype(np.float64)
    # official: the identity stands for a rejected pose (and counts as an estimate)
    rejected = np.eye(4) if opt["failure"] == "official" else nan_pose()
    row: dict[str, Any] = {"pc_overlap": inside.astype(np.uint8), "T_est": rejected,
                           "valid": opt["failure"] == "official", "time_solver_s": 0.0,
                           "num_corr": len(sel),
                           "num_inliers": 0, "corr_point_index": sel.astype(np.int32),
                           "corr_uv": uv.astype(np.float32), "grid_stride": stride}
    if len(sel) < opt["min_points"]:
        return row
    K_grid = grid_intrinsics(ctx["K"], stride, opt["cell_convention"])
    solver = get_solver(opt["solver"], **seeded(opt["solver_conf"], rng))
    T, ok, n_in, t_solve = solve(solver, CorrespondenceProblem(uv, ctx["points"][sel], K_grid))
    if not ok or np.linalg.norm(T[:3, 3]) >= opt["max_translation"]:
        T, ok = rejected, row["valid"]
    row.update(T_est=T, valid=ok, num_inliers=n_in, time_solver_s=t_solve)
    return row


def inverse_projection_pipeline(out: dict, ctx: dict, opt: dict, rng: np.random.Generator
                                ) -> dict:
    """See module doc. ``out``: ``pc_score`` (N,) in-frustum probability."""
    H, W = ctx["image"].shape[:2]
    scores = out["pc_score"]
    inside = scores > opt["frustum_threshold"]
    row: dict[str, Any] = {"pc_overlap": inside.astype(np.uint8), "T_est": nan_pose(),
                           "valid": False, "time_solver_s": 0.0, "num_corr": int(inside.sum()),
                           "num_inliers": 0}
    if not inside.any():
        return row
    solver = get_solver(opt["solver"], **seeded(opt["solver_conf"], rng))
    problem = ClassificationProblem(ctx["points"], scores, ctx["K"], W, H,
                                    opt["frustum_threshold"])
    T, ok, n_in, t_solve = solve(solver, problem)
    row.update(T_est=T, valid=ok, num_inliers=n_in, time_solver_s=t_solve)
    return row


def _check_grid(opt: Any) -> None:
    check_solver(opt.solver, dict(opt.solver_conf), "correspondence", "options")
    check_protocol_options(opt)
    if opt.min_points < 4:
        raise Corri2pError(f"options.min_points: {opt.min_points} < 4 (PnP needs 4 points)")


def _check_invproj(opt: Any) -> None:
    check_solver(opt.solver, dict(opt.solver_conf), "classification", "options")


def _validate(model: torch.nn.Module, loader: Any, device: torch.device, conf: Any
              ) -> dict[str, float]:
    return validate_deepi2p(model, loader, device, seed=conf.seed,
                            cell_convention=conf.loss.cell_convention)


# DeepI2P's own setting and the official code (docs/METHODS.md "Two protocols"; network keys:
# corri2p.models.conf.ModelConf): 20480 points, 128 + 128 nodes, k 16, its per-point head
# (736 -> 256 -> 256 -> 2 + grid classes, dropout 0.5), batch 8 at the paper profile; at cpu
# the same scaled as the cpu profile scales CorrI2P (points / 5, nodes and widths / 4).
# Cell corners with K / s, a fresh point subset per read, He-normal point layers, the official
# lr rule (x gamma after every step-th epoch), the identity for a rejected Grid Cls. pose, the
# official SO-Net arithmetic: cluster means sum / (count + 1e-5), no epsilon in the
# interpolation weights.
OFFICIAL = ProtocolLayer(
    train={"model": {"point_init": "he_normal", "head_dropout": 0.5,
                     "cluster_mean": "official", "interp_eps": 0.0},
           "loss": {"cell_convention": "corner"}, "lr_schedule": "official",
           "point_subset": "per_read"},
    profiles={"paper": {"num_points": 20480, "batch_size": 8,
                        "model": {"head_hidden": [256, 256],
                                  "point_encoder": {"num_node_a": 128, "num_node_b": 128,
                                                    "k_ab": 16}}},
              "cpu": {"num_points": 4096,
                      "model": {"head_hidden": [64, 64],
                                "point_encoder": {"num_node_a": 32, "num_node_b": 32,
                                                  "k_ab": 8}}}},
    options={"grid_cls": {"cell_convention": "corner", "failure": "official"}},
    doc="DeepI2P's own setting and the official code",
)


FAMILY = Family(
    name="deepi2p",
    description="DeepI2P: per-point frustum and grid classification, then a pose solver",
    model_conf=DeepI2PModelConf,
    build=build_model,
    loss=deepi2p_loss,
    loss_conf=LossConf,
    validate=_validate,
    pipelines={
        "grid_cls": Pipeline(grid_cls_pipeline, GridClsOptions, _check_grid,
                             "grid cell centres of in-frustum points, EPnP RANSAC"),
        "inverse_projection": Pipeline(inverse_projection_pipeline, InverseProjectionOptions,
                                       _check_invproj, "frustum labels, inverse projection"),
    },
    # Adam 1e-3 halved at 80 % of the run; at cpu the grid cells are 16x16 pixels on the
    # 80x256 image (the paper's 32x32 at 160x512, scaled with the image: the same 80 classes)
    profiles={"paper": {"lr_gamma": 0.5, "lr_step_epochs": 20},
              "cpu": {"model": {**CPU_MODEL, "stride": 16}, "loss": {"num_samples": 128},
                      "lr_gamma": 0.5, "lr_step_epochs": 8}},
    protocols={"official": OFFICIAL},
)
