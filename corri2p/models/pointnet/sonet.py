"""SO-Net-style point encoder (Li et al. 2018) as used by DeepI2P and CorrI2P.

Two node sets from farthest point sampling: ``node_a`` (clusters of points) and ``node_b``
(kNN groups of node_a clusters). Per point input: offset to its cluster mean, intensity,
normal (7 channels).
"""

from __future__ import annotations

import torch
from torch import nn

from ..layers import mlp1d, mlp2d
from .ops import gather_features, knn, segment_max, segment_mean, segment_sum

__all__ = ["SONetEncoder"]


class SONetEncoder(nn.Module):
    """Hierarchical point encoder.

    1. every point joins its nearest node_a; cluster means ``c_a``;
    2. PointNet on ``[p - c_a(p), intensity, normal]`` (Ca/2 channels), per-cluster max, scatter
       back, concatenate, second PointNet (Ca), per-cluster max -> node_a features (Ca);
    3. each node_b gathers its ``k_ab`` nearest cluster means: PointNet on
       ``[c_a - node_b, F_a]`` (Cb), max, concatenate back, PointNet (2Cb, Cb), max ->
       node_b features (Cb);
    4. PointNet on ``[node_b, F_b]`` (Cg/2, Cg), max -> global feature (Cg).

    Args:
        channels: (Ca, Cb, Cg), official (64, 256, 512).
        k_ab: neighbours of a node_b among the node_a clusters (paper: 32).
        k_interp: nearest node_a kept per point (for the decoder's interpolation; official 3).
        cluster_mean: ``clamped`` (``sum / max(count, 1)``, an empty cluster at its node) or
            ``official`` (``sum / (count + 1e-5)``, the denominator in float32 whatever the
            points' dtype, an empty cluster at 0; the official code).
    Forward:
        points (B, N, 3), intensity (B, N), normals (B, N, 3), node_a (B, Ma, 3), node_b
        (B, Mb, 3) -> dict: ``point_knn_a`` (B, N, k_interp) nearest node_a of each point,
        ``cluster_mean`` (B, Ma, 3), ``first`` (B, Ca/2, N), ``second`` (B, Ca, N),
        ``node_a_feat`` (B, Ca, Ma), ``node_b_feat`` (B, Cb, Mb), ``global`` (B, Cg), and the
        node coordinates ``node_a``, ``node_b``.
    """

    def __init__(self, channels: tuple[int, int, int] = (64, 256, 512), k_ab: int = 32,
                 k_interp: int = 3, cluster_mean: str = "clamped"):
        super().__init__()
        if cluster_mean not in ("clamped", "official"):
            raise ValueError(f"cluster_mean must be clamped or official, got {cluster_mean!r}")
        self.cluster_mean = cluster_mean
        ca, cb, cg = (int(c) for c in channels)
        if ca % 2:
            raise ValueError(f"Ca must be even, got {ca}")
        self.channels = {"first": ca // 2, "second": ca, "node_a": ca, "node_b": cb, "global": cg}
        self.k_ab = int(k_ab)
        self.k_interp = int(k_interp)
        self.first_pn = mlp1d(7, [ca // 2] * 3)
        self.second_pn = mlp1d(ca, [ca, ca])
        self.knn_before = mlp2d(3 + ca, [cb, cb])
        self.knn_after = mlp2d(2 * cb, [2 * cb, cb])
        self.final_pn = mlp1d(3 + cb, [cg // 2, cg])

    def forward(self, points: torch.Tensor, intensity: torch.Tensor, normals: torch.Tensor,
                node_a: torch.Tensor, node_b: torch.Tensor) -> dict[str, torch.Tensor]:
        B, N, _ = points.shape
        Ma = node_a.shape[1]
        if intensity.shape != (B, N) or normals.shape != (B, N, 3):
            raise ValueError(f"intensity must be (B, N) and normals (B, N, 3) for points "
                             f"{tuple(points.shape)}; got {tuple(intensity.shape)}, "
                             f"{tuple(normals.shape)}")
        if self.k_ab > Ma:
            raise ValueError(f"k_ab={self.k_ab} exceeds the {Ma} node_a")

        _, point_knn_a = knn(points, node_a, self.k_interp)  # (B, N, k)
        owner = point_knn_a[..., 0]  # nearest node_a of each point
        if self.cluster_mean == "official":  # sum / (count + 1e-5): an empty cluster at 0
            sums, counts = segment_sum(points.detach(), owner, Ma)
            # the official count is float32 whatever the points' dtype (a float mask)
            cluster_mean = sums / (counts.float()[..., None] + 1e-5)
        else:  # an empty cluster keeps its node position
            mean, counts = segment_mean(points.detach(), owner, Ma)
            cluster_mean = torch.where(counts[..., None] > 0, mean, node_a.detach())
        centre = torch.gather(cluster_mean, 1, owner[..., None].expand(B, N, 3))
        x = torch.cat(((points - centre).detach().transpose(1, 2), intensity[:, None],
                       normals.transpose(1, 2)), dim=1)  # (B, 7, N)

        first = self.first_pn(x)
        first_max = segment_max(first, owner, Ma)
        scattered = torch.gather(first_max, 2, owner[:, None].expand(-1, first.shape[1], -1))
        second = self.second_pn(torch.cat((first, scattered), dim=1))
        node_a_feat = segment_max(second, owner, Ma)

        _, ab_idx = knn(node_b, cluster_mean, self.k_ab)  # (B, Mb, k_ab)
        nb_xyz = gather_features(cluster_mean.transpose(1, 2), ab_idx)  # (B, 3, Mb, k)
        nb_xyz = (nb_xyz - node_b.transpose(1, 2)[..., None]).detach()
        y = self.knn_before(torch.cat((nb_xyz, gather_features(node_a_feat, ab_idx)), dim=1))
        y_max = y.amax(dim=3, keepdim=True)
        y = self.knn_after(torch.cat((y_max.expand_as(y), y), dim=1))
        node_b_feat = y.amax(dim=3)  # (B, Cb, Mb)

        g = self.final_pn(torch.cat((node_b.transpose(1, 2), node_b_feat), dim=1))
        return {
            "node_a": node_a,
            "node_b": node_b,
            "point_knn_a": point_knn_a,
            "cluster_mean": cluster_mean,
            "first": first,
            "second": second,
            "node_a_feat": node_a_feat,
            "node_b_feat": node_b_feat,
            "global": g.amax(dim=2),
        }
