"""Samplers: which output cells and which points a correspondence pipeline matches.

Image samplers return flat cell indices ``row * w + col`` of the (h, w) output grid (stride s);
point samplers return point indices. Names (paper Table II / Table V):

- ``score``: cells / points with predicted overlap score > threshold (CorrI2P);
- ``random``: a uniform random subset, sized as the paper's 2,048 of the 40 x 128 = 5,120
  cells and 8,192 of the 40,960 points, scaled to the actual grid and cloud;
- ``sift``: the cells holding an OpenCV SIFT keypoint of the input image
  (2D3D-MatchNet's image keypoints);
- ``iss``: open3d ISS keypoints of the cloud (``compute_iss_keypoints``);
- ``gt``: the ground-truth overlap (an oracle, for the feature-matching figure only).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["IMG_SAMPLERS", "PC_SAMPLERS", "REF_CELLS", "REF_POINTS", "scaled_count",
           "sift_keypoints", "sift_cells", "iss_keypoints", "sample_cells", "sample_points"]

REF_CELLS = 40 * 128  # output grid of the paper's 160 x 512 images
REF_POINTS = 40960
IMG_SAMPLERS = ("score", "random", "sift", "gt")
PC_SAMPLERS = ("score", "random", "iss", "gt")


def scaled_count(ref_count: int, ref_total: int, total: int) -> int:
    """``round(ref_count * total / ref_total)``, clipped to [1, total]."""
    return int(min(max(round(ref_count * total / ref_total), 1), total))


def sift_keypoints(image: np.ndarray, **sift_conf: Any) -> np.ndarray:
    """OpenCV SIFT keypoint positions (K, 2) as (u, v) pixels (pixel centres at integers) of an
    (H, W, 3) uint8 RGB image; ``sift_conf`` goes to ``cv2.SIFT_create``."""
    import cv2

    gray = cv2.cvtColor(np.ascontiguousarray(image, dtype=np.uint8), cv2.COLOR_RGB2GRAY)
    kps = cv2.SIFT_create(**sift_conf).detect(gray, None)
    if not kps:
        return np.zeros((0, 2))
    return np.array([kp.pt for kp in kps], dtype=np.float64)


def sift_cells(image: np.ndarray, stride: int, **sift_conf: Any) -> np.ndarray:
    """Distinct flat cells ``row * w + col`` of the stride-``s`` grid holding a SIFT keypoint:
    ``col = floor((u + 0.5) / s)``, ``row = floor((v + 0.5) / s)``."""
    H, W = image.shape[:2]
    h, w = H // stride, W // stride
    uv = sift_keypoints(image, **sift_conf)
    col = np.clip(np.floor((uv[:, 0] + 0.5) / stride), 0, w - 1).astype(np.int64)
    row = np.clip(np.floor((uv[:, 1] + 0.5) / stride), 0, h - 1).astype(np.int64)
    return np.unique(row * w + col)


def iss_keypoints(points: np.ndarray, **iss_conf: Any) -> np.ndarray:
    """Indices (sorted) of the ISS keypoints of an (N, 3) cloud (open3d
    ``compute_iss_keypoints``; radii 0 let open3d derive them from the cloud resolution)."""
    import open3d as o3d

    pts = np.ascontiguousarray(points, dtype=np.float64)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    kp = o3d.geometry.keypoint.compute_iss_keypoints(pcd, **iss_conf)
    kp_xyz = np.asarray(kp.points)
    if len(kp_xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    tree = o3d.geometry.KDTreeFlann(pcd)
    idx = [tree.search_knn_vector_3d(p, 1)[1][0] for p in kp_xyz]
    return np.unique(np.asarray(idx, dtype=np.int64))


def _score_cells(ctx: dict, opt: dict, rng: np.random.Generator) -> np.ndarray:
    return np.flatnonzero(ctx["img_score"].reshape(-1) > opt["threshold"])


def _random_cells(ctx: dict, opt: dict, rng: np.random.Generator) -> np.ndarray:
    total = ctx["img_score"].size
    n = scaled_count(opt["num_pixels"], REF_CELLS, total)
    return np.sort(rng.choice(total, n, replace=False))


def _sift_cells(ctx: dict, opt: dict, rng: np.random.Generator) -> np.ndarray:
    return sift_cells(ctx["image"], ctx["stride"], **opt.get("sift_conf", {}))


def _gt_cells(ctx: dict, opt: dict, rng: np.random.Generator) -> np.ndarray:
    return np.flatnonzero(ctx["gt_img_overlap"].reshape(-1))


def _score_points(ctx: dict, opt: dict, rng: np.random.Generator) -> np.ndarray:
    return np.flatnonzero(ctx["pc_score"] > opt["threshold"])


def _random_points(ctx: dict, opt: dict, rng: np.random.Generator) -> np.ndarray:
    total = ctx["points"].shape[0]
    n = scaled_count(opt["num_points"], REF_POINTS, total)
    return np.sort(rng.choice(total, n, replace=False))


def _iss_points(ctx: dict, opt: dict, rng: np.random.Generator) -> np.ndarray:
    return iss_keypoints(ctx["points"], **opt.get("iss_conf", {}))


def _gt_points(ctx: dict, opt: dict, rng: np.random.Generator) -> np.ndarray:
    return np.flatnonzero(ctx["gt_pc_overlap"])


_IMG: dict[str, Callable] = {"score": _score_cells, "random": _random_cells,
                             "sift": _sift_cells, "gt": _gt_cells}
_PC: dict[str, Callable] = {"score": _score_points, "random": _random_points,
                            "iss": _iss_points, "gt": _gt_points}


def sample_cells(name: str, ctx: dict, opt: dict, rng: np.random.Generator) -> np.ndarray:
    """Selected flat cells of one pair. ``ctx``: ``img_score`` (h, w), ``image`` (H, W, 3)
    uint8, ``stride``, ``gt_img_overlap`` (h, w) (for ``gt``); ``opt``: ``threshold``,
    ``num_pixels``, ``sift_conf``."""
    if name not in _IMG:
        raise ValueError(f"unknown image sampler {name!r}; known: {', '.join(IMG_SAMPLERS)}")
    return _IMG[name](ctx, opt, rng)


def sample_points(name: str, ctx: dict, opt: dict, rng: np.random.Generator) -> np.ndarray:
    """Selected point indices of one pair. ``ctx``: ``pc_score`` (N,), ``points`` (N, 3),
    ``gt_pc_overlap`` (N,) (for ``gt``); ``opt``: ``threshold``, ``num_points``,
    ``iss_conf``."""
    if name not in _PC:
        raise ValueError(f"unknown point sampler {name!r}; known: {', '.join(PC_SAMPLERS)}")
    return _PC[name](ctx, opt, rng)
