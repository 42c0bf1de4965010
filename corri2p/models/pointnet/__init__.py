"""Point-cloud encoders and the point operations they use (pure torch, CPU and GPU)."""

from .ops import (
    farthest_point_sample,
    gather_features,
    interpolate_features,
    knn,
    sample_nodes,
    segment_max,
    segment_mean,
    segment_sum,
)
from .sonet import SONetEncoder

__all__ = [
    "SONetEncoder",
    "farthest_point_sample",
    "gather_features",
    "interpolate_features",
    "knn",
    "sample_nodes",
    "segment_max",
    "segment_mean",
    "segment_sum",
]
