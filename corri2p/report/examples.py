"""Example visualisations of test pairs (paper Figs. 9-10): predicted overlap on image and
points, and 2D-3D correspondences coloured by correctness."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..data.pairs import PairFile
from ..eval.predictions import read_predictions
from ..geometry import in_image_mask, project, scale_intrinsics, transform_points
from ..plotting import finish_figure

__all__ = ["overlap_examples"]


def _share(mask: np.ndarray) -> str:
    """The share of True entries as a percentage (0% when empty)."""
    return f"{mask.mean() if len(mask) else 0:.0%}"


def _pick(n_pairs: int, k: int) -> list[int]:
    return sorted({int(i) for i in np.linspace(0, n_pairs - 1, k)}) if n_pairs else []


def overlap_examples(results: Sequence, test_file: Path, out: Path, k: int = 3) -> list[Path]:
    """Write ``fig9_overlap_examples.png`` and ``fig10_correspondences.png`` for up to ``k``
    test pairs, using the methods whose predictions hold the overlap / correspondence fields."""
    import matplotlib.pyplot as plt

    preds = {}
    for r in results:
        if (r.spec.source == "method" and r.spec.protocol == "corrected"
                and r.predictions is not None and Path(r.predictions).exists()):
            preds[r.spec.name] = (r.spec.label, read_predictions(r.predictions))
    overlap = [(n, lab, p) for n, (lab, p) in preds.items()
               if "img_overlap" in p.extra or "pc_overlap" in p.extra][:3]
    corr = [(n, lab, p) for n, (lab, p) in preds.items() if "corr_uv" in p.extra][:3]
    written: list[Path] = []
    with PairFile(test_file) as f:
        idx = _pick(len(f), k)
        pairs = [f[i] for i in idx]
    if not pairs:
        return written

    if overlap:
        cols = 1 + len(overlap)
        fig, axes = plt.subplots(len(pairs), cols, figsize=(4.2 * cols, 1.6 * len(pairs) + 0.6),
                                 squeeze=False)
        for row, pair in enumerate(pairs):
            H, W = pair["image"].shape[:2]
            X = transform_points(pair["T_cam_pc"], pair["points"].astype(np.float64))
            uv, z = project(pair["K"], X)
            gt_in = in_image_mask(uv, z, W, H)
            ax = axes[row, 0]
            ax.imshow(pair["image"])
            ax.scatter(uv[gt_in, 0], uv[gt_in, 1], s=0.3, c=z[gt_in], cmap="turbo")
            ax.set_title("ground truth: in-image points" if row == 0 else "", fontsize=8)
            for c, (_, label, p) in enumerate(overlap, start=1):
                ax = axes[row, c]
                ax.imshow(pair["image"])
                j = p.index().get(pair["pair_id"])
                if j is not None and "img_overlap" in p.extra:
                    cells = p.extra["img_overlap"][j].astype(float)
                    ax.imshow(cells, cmap="Greens", alpha=0.45, extent=(-0.5, W - 0.5, H - 0.5,
                                                                        -0.5), vmin=0, vmax=1)
                if j is not None and "pc_overlap" in p.extra:
                    pr = p.extra["pc_overlap"][j].astype(bool)
                    colours = np.where(pr[gt_in], "lime", "red")
                    ax.scatter(uv[gt_in, 0], uv[gt_in, 1], s=0.3, c=colours)
                ax.set_xlim(-0.5, W - 0.5)
                ax.set_ylim(H - 0.5, -0.5)
                if row == 0:
                    ax.set_title(label, fontsize=8)
        title = ("Fig. 9: overlap detection on test pairs (dark green: predicted overlap cells; "
                 "in-image points found: lime, missed: red)")
        written.append(finish_figure(fig, axes, title, out / "fig9_overlap_examples.png",
                                     axis_off=True))

    if corr:
        cols = len(corr)
        # methods match at different grids (CorrI2P 4 px cells, Grid Cls. its classifier cells):
        # colour against one pixel tolerance, the coarsest grid's cell, and name both in titles
        common = max(int(p.attrs.get("grid_stride", 4)) for _, _, p in corr)
        fig, axes = plt.subplots(len(pairs), cols, figsize=(4.2 * cols, 1.6 * len(pairs) + 0.6),
                                 squeeze=False)
        for row, pair in enumerate(pairs):
            H, W = pair["image"].shape[:2]
            for c, (_, label, p) in enumerate(corr):
                ax = axes[row, c]
                ax.imshow(pair["image"])
                j = p.index().get(pair["pair_id"])
                if j is not None:
                    stride = int(p.attrs.get("grid_stride", 4))
                    K_grid = scale_intrinsics(pair["K"], 1.0 / stride)
                    pi = p.extra["corr_point_index"][j].astype(int)
                    uv_m = p.extra["corr_uv"][j].reshape(-1, 2)
                    X = transform_points(pair["T_cam_pc"], pair["points"][pi].astype(np.float64))
                    uv_gt, zz = project(K_grid, X)
                    err_px = stride * np.linalg.norm(uv_m - uv_gt, axis=1)  # input pixels
                    own = (zz > 0) & (err_px < stride)
                    ok = (zz > 0) & (err_px < common)
                    # back to image pixels: u = stride (u_grid + 0.5) - 0.5
                    px = stride * (uv_m + 0.5) - 0.5
                    ax.scatter(px[:, 0], px[:, 1], s=0.6, c=np.where(ok, "lime", "red"))
                    ax.set_title(f"{label}: {_share(ok)} within {common} px"
                                 + (f", {_share(own)} within its {stride} px cell"
                                    if stride != common else ""), fontsize=8)
                ax.set_xlim(-0.5, W - 0.5)
                ax.set_ylim(H - 0.5, -0.5)
        title = (f"Fig. 10: 2D-3D correspondences on test pairs (lime: matched within {common} "
                 "px of the truth, red: farther)")
        written.append(finish_figure(fig, axes, title, out / "fig10_correspondences.png",
                                     axis_off=True))
    return written
