"""Figures of the paper from scored rows (PNG): Fig. 6 registration recall, Fig. 7a
feature-matching recall, Fig. 8 error histograms."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..plotting import finish_figure
from .rows import MethodResult, legend_label

__all__ = ["FIGURES", "fig_registration_recall", "fig_matching_recall", "fig_histograms"]

FIGURES = {
    "fig6_registration_recall.png": "Fig. 6: registration recall over RTE / RRE thresholds",
    "fig7_matching_recall.png": "Fig. 7a: feature-matching recall over τ1 / τ2",
    "fig8_error_histograms.png": "Fig. 8: RTE / RRE histograms",
    "fig9_overlap_examples.png": "Fig. 9: overlap detection on test pairs",
    "fig10_correspondences.png": "Fig. 10: 2D-3D correspondences on test pairs",
}


def fig_registration_recall(results: Sequence[MethodResult], path: Path) -> Path | None:
    import matplotlib.pyplot as plt

    sel = [r for r in results if "table1" in r.spec.groups]
    if not sel:
        return None
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for r in sel:
        c = r.scores.curves
        ls = "--" if r.spec.protocol == "official" else "-"
        ax[0].plot(c["reg_rte_thresholds"], c["reg_recall_rte"], ls, label=legend_label(r))
        ax[1].plot(c["reg_rre_thresholds"], c["reg_recall_rre"], ls, label=legend_label(r))
    ax[0].set(xlabel="RTE threshold (m)", ylabel="registration recall", ylim=(0, 1.02))
    ax[1].set(xlabel="RRE threshold (deg)", ylabel="registration recall", ylim=(0, 1.02))
    return finish_figure(fig, ax, "Fig. 6: registration recall", path, legend=True)


def fig_matching_recall(results: Sequence[MethodResult], path: Path) -> Path | None:
    import matplotlib.pyplot as plt

    from ..eval.score import TAU1, TAU1_AT, TAU2, TAU2_AT

    sel = [r for r in results if "fig7" in r.spec.groups and "match_r_pair" in r.scores.curves]
    if not sel:
        return None
    i1 = int(np.argmin(np.abs(TAU1 - TAU1_AT)))
    i2 = int(np.argmin(np.abs(TAU2 - TAU2_AT)))
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    for r in sel:
        c = r.scores.curves
        ax[0].plot(c["match_tau1"], c["match_r_pair"], label=legend_label(r))
        ax[1].plot(c["match_tau1"], c["match_r_frag"][:, i2], label=legend_label(r))
        ax[2].plot(c["match_tau2"], c["match_r_frag"][i1, :], label=legend_label(r))
    ax[0].set(xlabel="τ1 inlier distance (cells)", ylabel="R_pair")
    ax[1].set(xlabel="τ1 inlier distance (cells)", ylabel=f"R_frag (τ2 = {TAU2_AT:g})")
    ax[2].set(xlabel="τ2 inlier ratio", ylabel=f"R_frag (τ1 = {TAU1_AT:g} cell)")
    return finish_figure(fig, ax, "Fig. 7a: feature-matching recall", path, legend=True,
                         ylim=(0, 1.02))


def fig_histograms(results: Sequence[MethodResult], path: Path) -> Path | None:
    import matplotlib.pyplot as plt

    sel = [r for r in results if "table1" in r.spec.groups]
    if not sel:
        return None
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for r in sel:
        pp = r.scores.per_pair
        ok = pp["success_5m_10deg"].to_numpy()
        w = np.full(ok.sum(), 100.0 / max(len(pp), 1))
        ax[0].hist(pp["rte_m"][ok], bins=np.linspace(0, 5, 26), weights=w, histtype="step",
                   label=legend_label(r), linewidth=1.5)
        ax[1].hist(pp["rre_deg"][ok], bins=np.linspace(0, 10, 26), weights=w, histtype="step",
                   label=legend_label(r), linewidth=1.5)
    ax[0].set(xlabel="RTE (m)", ylabel="% of test pairs")
    ax[1].set(xlabel="RRE (deg)", ylabel="% of test pairs")
    return finish_figure(fig, ax, "Fig. 8: error histograms (successful pairs, RTE < 5 m and "
                         "RRE < 10°)", path, legend=True)


