"""Synthetic solver problems with known ground truth (for tests and ``benchmark/perf.py solvers``).

Correspondences: pixels drawn uniformly on the grid of ``K``, depths ``U(z_min, z_max)``,
back-projected into the camera, moved into the pc frame by the protocol's random ground-plane
transform (``X_pc = R X_cam + t``, ground truth ``T_cam_pc`` its inverse); pixel noise
``N(0, noise_px)``; a fraction ``outlier_ratio`` of the pixels replaced by uniform random pixels.

Classifications: a scan around the origin of the camera frame (a ground plane 1.7 m below the
camera plus vertical walls), labelled in-image with the ground truth; ``flip_ratio`` of the labels
flipped; ``T_cam_pc`` has a uniform yaw and a translation inside the DeepI2P bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from corri2p.geometry import (
    ground_plane_transform,
    in_image_mask,
    project,
    random_ground_plane_transform,
    se3_inverse,
    transform_points,
)
from corri2p.solvers.base import ClassificationProblem, CorrespondenceProblem

__all__ = [
    "K_QUARTER",
    "K_IMAGE",
    "make_correspondence_problem",
    "make_classification_problem",
    "make_grid_problem",
    "SyntheticCase",
]

# KITTI 160x512 image (fx ~ 718.9 * 0.5) and its 1/4 grid 40x128 (half-pixel aligned).
K_IMAGE = np.array([[359.4, 0.0, 255.5], [0.0, 359.4, 79.5], [0.0, 0.0, 1.0]])
SIZE_IMAGE = (512, 160)
K_QUARTER = np.array([[89.85, 0.0, 63.5], [0.0, 89.85, 19.5], [0.0, 0.0, 1.0]])
SIZE_QUARTER = (128, 40)


@dataclass(frozen=True)
class SyntheticCase:
    problem: CorrespondenceProblem | ClassificationProblem
    T_cam_pc: np.ndarray
    truth: np.ndarray  # inlier mask (correspondences) or true in-image labels (classification)


def make_correspondence_problem(
    rng: np.random.Generator,
    n: int = 5000,
    outlier_ratio: float = 0.8,
    noise_px: float = 0.3,
    K: np.ndarray = K_QUARTER,
    size: tuple[int, int] = SIZE_QUARTER,
    z_range: tuple[float, float] = (3.0, 60.0),
) -> SyntheticCase:
    """``n`` correspondences, ``round(outlier_ratio n)`` of them outliers (see module doc)."""
    W, H = size
    uv = rng.uniform([-0.5, -0.5], [W - 0.5, H - 0.5], size=(n, 2))
    z = rng.uniform(*z_range, size=n)
    Kinv = np.linalg.inv(K)
    X_cam = (np.c_[uv, np.ones(n)] @ Kinv.T) * z[:, None]
    T_pc_cam = random_ground_plane_transform(rng)
    xyz = transform_points(T_pc_cam, X_cam)
    uv_obs = uv + rng.normal(0.0, noise_px, size=uv.shape) if noise_px > 0 else uv.copy()
    n_out = int(round(outlier_ratio * n))
    out_idx = rng.choice(n, n_out, replace=False)
    uv_obs[out_idx] = rng.uniform([-0.5, -0.5], [W - 0.5, H - 0.5], size=(n_out, 2))
    inlier = np.ones(n, bool)
    inlier[out_idx] = False
    return SyntheticCase(CorrespondenceProblem(uv_obs, xyz, K), se3_inverse(T_pc_cam), inlier)


def _scan(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) camera-frame points of a street-like 360-degree scan (y down, ground y = 1.7)."""
    n_ground = n // 2
    r = np.sqrt(rng.uniform(2.0**2, 40.0**2, n_ground))
    a = rng.uniform(-np.pi, np.pi, n_ground)
    ground = np.c_[r * np.cos(a), np.full(n_ground, 1.7), r * np.sin(a)]
    ground[:, 1] += rng.normal(0, 0.03, n_ground)
    n_wall = n - n_ground
    # walls: a street along z at x = +-8 m, plus random box faces farther away
    side = rng.choice([-1.0, 1.0], n_wall)
    walls = np.c_[side * rng.uniform(7.0, 9.0, n_wall), rng.uniform(-6.0, 1.7, n_wall),
                  rng.uniform(-40.0, 40.0, n_wall)]
    k = n_wall // 3
    ang = rng.uniform(-np.pi, np.pi, k)
    rad = rng.uniform(12.0, 35.0, k)
    walls[:k] = np.c_[rad * np.cos(ang), rng.uniform(-5.0, 1.7, k), rad * np.sin(ang)]
    return np.vstack([ground, walls])


def make_classification_problem(
    rng: np.random.Generator,
    n: int = 20480,
    flip_ratio: float = 0.03,
    K: np.ndarray = K_IMAGE,
    size: tuple[int, int] = SIZE_IMAGE,
    t_range: tuple[float, float, float] = (4.0, 0.0, 8.0),
) -> SyntheticCase:
    """A frustum-classification problem: ``n`` points, labels flipped with ``flip_ratio``."""
    W, H = size
    X_cam = _scan(rng, n)
    yaw = rng.uniform(-np.pi, np.pi)
    t = rng.uniform(-np.asarray(t_range), np.asarray(t_range))
    T_cam_pc = ground_plane_transform(yaw, t[0], t[2])
    T_cam_pc[1, 3] = t[1]
    pts_pc = transform_points(se3_inverse(T_cam_pc), X_cam)
    uv, z = project(K, X_cam)
    truth = in_image_mask(uv, z, W, H)
    flip = rng.random(n) < flip_ratio
    labels = np.where(flip, ~truth, truth)
    return SyntheticCase(ClassificationProblem(pts_pc, labels.astype(np.float64), K, W, H),
                         T_cam_pc, truth)


def make_grid_problem(
    rng: np.random.Generator,
    stride: int,
    wrong_ratio: float = 0.0,
    n: int = 3000,
    K: np.ndarray = K_IMAGE,
    size: tuple[int, int] = SIZE_IMAGE,
    z_range: tuple[float, float] = (3.0, 60.0),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Perfect grid labels (what a perfect Grid Cls. network, or CorrI2P matching every point
    to the cell it falls in, would give): ``n`` points seen at pixels uniform over the image of
    ``K`` at depths ``U(z_range)``, moved into frame pc by the protocol's random ground-plane
    transform, each labelled with the index ``(col, row)`` of the ``stride``-pixel cell it
    falls in (``col = floor((u + 0.5) / stride)``, the pixel-centre convention of ``K``);
    ``wrong_ratio`` of them get a uniformly random cell instead.

    Returns (cells (n, 2) float64 column, row; xyz (n, 3) in frame pc; T_cam_pc (4, 4)).
    Solve with ``K_cell = grid_intrinsics(K, stride, convention)``.
    """
    W, H = size
    uv = rng.uniform([-0.5, -0.5], [W - 0.5, H - 0.5], size=(n, 2))
    z = rng.uniform(*z_range, size=n)
    X_cam = (np.c_[uv, np.ones(n)] @ np.linalg.inv(K).T) * z[:, None]
    T_pc_cam = random_ground_plane_transform(rng)
    w, h = W // stride, H // stride
    cells = np.minimum(np.floor((uv + 0.5) / stride), [w - 1, h - 1])
    wrong = rng.random(n) < wrong_ratio
    cells[wrong] = np.c_[rng.integers(0, w, wrong.sum()), rng.integers(0, h, wrong.sum())]
    return cells, transform_points(T_pc_cam, X_cam), se3_inverse(T_pc_cam)
