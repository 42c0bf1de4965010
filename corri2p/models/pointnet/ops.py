"""Point operations in plain torch (no custom CUDA extension): farthest point sampling, kNN,
gathering, per-cluster (segment) reductions and kNN interpolation.

Coordinates are ``(B, N, 3)``; features are channels-first ``(B, C, N)``.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = [
    "farthest_point_sample",
    "farthest_point_sample_np",
    "sample_nodes",
    "knn",
    "gather_features",
    "segment_max",
    "segment_sum",
    "segment_mean",
    "interpolate_features",
]


def farthest_point_sample(points: torch.Tensor, m: int, start: int = 0) -> torch.Tensor:
    """Batched farthest point sampling, ``(B, N, 3) -> (B, m)`` indices.

    Iteratively picks ``argmax_i min_j |p_i - p_sel_j|^2`` starting from index ``start``;
    deterministic (ties go to the lowest index). O(m N) work, vectorised over the batch.
    """
    B, N, _ = points.shape
    if m > N:
        raise ValueError(f"cannot sample {m} of {N} points")
    idx = torch.empty(B, m, dtype=torch.long, device=points.device)
    dist = torch.full((B, N), float("inf"), dtype=points.dtype, device=points.device)
    cur = torch.full((B,), int(start), dtype=torch.long, device=points.device)
    ar = torch.arange(B, device=points.device)
    for i in range(m):
        idx[:, i] = cur
        d = ((points - points[ar, cur][:, None, :]) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        cur = dist.argmax(dim=1)
    return idx


def farthest_point_sample_np(points: np.ndarray, m: int, start: int = 0) -> np.ndarray:
    """Farthest point sampling of one cloud (N, 3) on the CPU with the ``fpsample`` package
    (same result as :func:`farthest_point_sample` up to ties); falls back to the torch one."""
    try:
        import fpsample
    except ImportError:  # pragma: no cover - fpsample is an optional dependency
        return farthest_point_sample(torch.from_numpy(points)[None], m, start)[0].numpy()
    return np.asarray(fpsample.fps_sampling(np.ascontiguousarray(points, np.float32), m,
                                            start_idx=start), dtype=np.int64)


def sample_nodes(
    points: torch.Tensor, m: int, pool_factor: int = 8, generator: torch.Generator | None = None
) -> torch.Tensor:
    """SO-Net nodes: FPS of ``m`` nodes out of ``pool_factor * m`` random points.

    Args:
        points: (B, N, 3).
        m: number of nodes.
        pool_factor: size of the random pool relative to m (official code: 8, 2048 for 256).
        generator: torch generator of the random pool (on the CPU); None uses the global RNG.
    Returns:
        (B, m, 3) node coordinates.
    """
    B, N, _ = points.shape
    pool = min(N, int(pool_factor) * m)
    if pool < N:
        keys = torch.rand(B, N, generator=generator).to(points.device)
        choice = keys.topk(pool, dim=1).indices  # a random subset of size pool per sample
    else:
        choice = torch.arange(N, device=points.device).expand(B, N)
    pool_pts = torch.gather(points, 1, choice[..., None].expand(B, pool, 3))
    sel = farthest_point_sample(pool_pts.detach(), m)
    return torch.gather(pool_pts, 1, sel[..., None].expand(B, m, 3))


def knn(query: torch.Tensor, ref: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """k nearest neighbours of each query among ref points (Euclidean).

    Args:
        query: (B, M, 3); ref: (B, N, 3); k <= N.
    Returns:
        dist (B, M, k) ascending, idx (B, M, k) into ref.
    """
    d = torch.cdist(query.detach(), ref.detach(), compute_mode="donot_use_mm_for_euclid_dist")
    dist, idx = d.topk(k, dim=2, largest=False, sorted=True)
    return dist, idx


def gather_features(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``out[b, c, m, j] = features[b, c, idx[b, m, j]]``: (B, C, N), (B, M, k) -> (B, C, M, k)."""
    B, C, _ = features.shape
    _, M, k = idx.shape
    flat = idx.reshape(B, 1, M * k).expand(B, C, M * k)
    return torch.gather(features, 2, flat).reshape(B, C, M, k)


def segment_max(features: torch.Tensor, segment: torch.Tensor, num_segments: int) -> torch.Tensor:
    """Per-cluster max: ``out[b, c, s] = max_{i: segment[b, i] = s} features[b, c, i]``, 0 for
    an empty cluster. (B, C, N), (B, N) long -> (B, C, S). Uses ``Tensor.scatter_reduce``
    (CPU and GPU; its gradient goes to the arg-max entries)."""
    B, C, _ = features.shape
    out = features.new_zeros(B, C, num_segments)
    index = segment[:, None, :].expand_as(features)
    return out.scatter_reduce(2, index, features, reduce="amax", include_self=False)


def segment_sum(
    values: torch.Tensor, segment: torch.Tensor, num_segments: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-cluster sum of (B, N, D) values -> ((B, S, D) sums, (B, S) counts, in the values'
    dtype); an empty cluster sums to 0."""
    B, N, D = values.shape
    sums = values.new_zeros(B, num_segments, D).scatter_add(
        1, segment[..., None].expand(B, N, D), values)
    counts = values.new_zeros(B, num_segments).scatter_add(1, segment, values.new_ones(B, N))
    return sums, counts


def segment_mean(
    values: torch.Tensor, segment: torch.Tensor, num_segments: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-cluster mean ``sum / max(count, 1)`` of (B, N, D) values -> ((B, S, D) means,
    (B, S) counts); the mean of an empty cluster is 0."""
    sums, counts = segment_sum(values, segment, num_segments)
    return sums / counts.clamp(min=1)[..., None], counts


def interpolate_features(
    query: torch.Tensor, ref: torch.Tensor, ref_features: torch.Tensor, idx: torch.Tensor,
    eps: float = 1e-8
) -> torch.Tensor:
    """kNN interpolation of node features onto query points (official CorrI2P weights).

    ``f(q) = sum_j w_j F[idx_j]`` with ``w_j = 1 - d_j / (sum_l d_l + eps)`` over the k
    neighbours (the official code: ``eps = 0``; the weights sum to k - 1).

    Args:
        query: (B, N, 3); ref: (B, M, 3); ref_features: (B, C, M); idx: (B, N, k) into ref;
        eps: added to the distance sum (0: a query on all k neighbours gives NaN, as the
            official code).
    Returns:
        (B, C, N).
    """
    B, N, k = idx.shape
    nb = torch.gather(ref, 1, idx.reshape(B, N * k, 1).expand(B, N * k, 3)).reshape(B, N, k, 3)
    d = (query[:, :, None, :] - nb).norm(dim=-1)
    w = 1.0 - d / (d.sum(dim=-1, keepdim=True) + eps)
    return (gather_features(ref_features, idx) * w[:, None]).sum(dim=-1)
