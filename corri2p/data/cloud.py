"""Point-cloud steps shared by the KITTI and nuScenes preps: cleaning, voxel downsampling,
intensity transfer, normals, fixed-size sampling and the random ground-plane perturbation."""

from __future__ import annotations

from typing import Any

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from .. import exact
from ..geometry import random_ground_plane_transform, rng_for, se3_inverse, transform_points

__all__ = [
    "voxel_downsample",
    "nearest_intensity",
    "estimate_normals",
    "sample_fixed",
    "perturb_pair",
]


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """open3d voxel-grid downsampling: one point (the centroid) per occupied ``voxel`` cube.

    Args:
        points: (N, 3) float.
    Returns:
        (M, 3) float64, M <= N.
    """
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    return np.asarray(pcd.voxel_down_sample(voxel).points)


def nearest_intensity(query: np.ndarray, points: np.ndarray, intensity: np.ndarray) -> np.ndarray:
    """Intensity of the nearest raw point for every query point (KD-tree), shape (M,)."""
    # an unbalanced tree builds in half the time and answers 1-NN queries as fast
    _, idx = cKDTree(points, balanced_tree=False, compact_nodes=False).query(query, k=1)
    return np.asarray(intensity)[idx]


def estimate_normals(points: np.ndarray, radius: float, max_nn: int,
                     up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Normals by PCA over a hybrid KD search (``radius``, at most ``max_nn`` neighbours),
    oriented to agree with ``up`` (KITTI: +z of the velodyne frame). Shape (M, 3), unit length
    (zeros for points without enough neighbours)."""
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    pcd.orient_normals_to_align_with_direction(np.asarray(up, np.float64))
    normals = np.asarray(pcd.normals)
    return np.nan_to_num(normals, nan=0.0)


def sample_fixed(n_total: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of exactly ``n`` of ``n_total`` points: a random subset without replacement, or,
    with fewer points, every point tiled as often as it fits and topped up at random."""
    if n_total <= 0:
        raise ValueError("no points to sample from")
    if n_total >= n:
        return np.sort(rng.choice(n_total, n, replace=False))
    reps = n // n_total
    extra = rng.choice(n_total, n - reps * n_total, replace=False)
    return np.concatenate([np.tile(np.arange(n_total), reps), np.sort(extra)])


def perturb_pair(
    pair_id: str,
    seed: int,
    points_cam: np.ndarray,
    normals_cam: np.ndarray,
    max_translation: float,
) -> dict[str, Any]:
    """Apply the seeded ground-plane perturbation to a camera-frame cloud.

    ``X_pc = T_pc_cam X_cam`` with ``T_pc_cam`` drawn from ``rng_for(seed, pair_id,
    "transform")``; returns ``points`` (float32, frame pc), ``normals`` (rotated) and the
    ground truth ``T_cam_pc = inv(T_pc_cam)``.
    """
    T_pc_cam = random_ground_plane_transform(rng_for(seed, pair_id, "transform"), max_translation)
    return {
        "points": transform_points(T_pc_cam, points_cam).astype(np.float32),
        "normals": exact.matmul(normals_cam, T_pc_cam[:3, :3].T).astype(np.float32),
        "T_cam_pc": se3_inverse(T_pc_cam),
    }
