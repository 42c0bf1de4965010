"""Evaluation metrics, pure numpy: pose errors and their aggregations, overlap detection scores,
feature-matching recall. Every pose function takes T_cam_pc (estimated, ground truth)."""

from corri2p.metrics.matching import inlier_ratios, matching_recall, reprojection_errors
from corri2p.metrics.overlap import (
    gt_pixel_overlap,
    gt_point_overlap,
    mean_overlap_scores,
    overlap_scores,
    pixel_overlap_scores,
    point_overlap_scores,
)
from corri2p.metrics.pose import (
    ALL_PAIRS_THRESHOLDS,
    PAPER_THRESHOLDS,
    RIGID_TOL,
    PoseErrors,
    bootstrap_ci,
    pose_defects,
    pose_errors,
    recall_curve,
    registration_recall,
    rre,
    rre_geodesic,
    rte,
    success_mask,
    summarize_all_pairs,
    summarize_successful,
)

__all__ = [
    "ALL_PAIRS_THRESHOLDS", "PAPER_THRESHOLDS", "PoseErrors", "pose_errors", "recall_curve",
    "registration_recall", "rre", "rre_geodesic", "rte", "success_mask", "summarize_all_pairs",
    "summarize_successful", "overlap_scores", "point_overlap_scores", "pixel_overlap_scores",
    "mean_overlap_scores", "gt_point_overlap", "gt_pixel_overlap", "reprojection_errors",
    "inlier_ratios", "matching_recall", "RIGID_TOL", "bootstrap_ci", "pose_defects",
]
