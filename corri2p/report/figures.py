"""Figures of the paper from scored rows (PNG): Fig. 6 registration recall, Fig. 7a
feature-matching recall, Fig. 8 error histograms."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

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


def _method_styles(rows: Sequence[MethodResult]) -> dict[str, Any]:
    """One colour per method (its label), shared by its protocols; a protocol's line style:
    solid for ``corrected``, dashed for ``official``."""
    import matplotlib.pyplot as plt

    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labels = list(dict.fromkeys(r.spec.label for r in rows))
    return {label: colours[i % len(colours)] for i, label in enumerate(labels)}


def _dash(r: MethodResult) -> str:
    return "--" if r.spec.protocol == "official" else "-"


def fig_registration_recall(results: Sequence[MethodResult], path: Path) -> Path | None:
    """Fig. 6: registration recall over RTE and RRE thresholds; a method's colour is the same
    under both protocols (official dashed), one legend beside the two panels."""
    import matplotlib.pyplot as plt

    sel = [r for r in results if "table1" in r.spec.groups]
    if not sel:
        return None
    colour = _method_styles(sel)
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    handles = []
    for r in sel:
        c = r.scores.curves
        kw = {"color": colour[r.spec.label], "linestyle": _dash(r), "linewidth": 1.6}
        (line,) = ax[0].plot(c["reg_rte_thresholds"], c["reg_recall_rte"], **kw)
        ax[1].plot(c["reg_rre_thresholds"], c["reg_recall_rre"], **kw)
        handles.append((line, legend_label(r)))
    ax[0].set(xlabel="RTE threshold (m)", ylabel="registration recall", ylim=(0, 1.02))
    ax[1].set(xlabel="RRE threshold (deg)", ylabel="registration recall", ylim=(0, 1.02))
    return finish_figure(fig, ax, "Fig. 6: registration recall", path, fig_legend=handles)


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
    """Fig. 8: RTE and RRE histograms of the successful pairs, in small multiples: a row per
    method (its protocols overlaid, official dashed), the RTE and RRE columns sharing their
    axes, so that the shapes compare down a column."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    sel = [r for r in results if "table1" in r.spec.groups]
    if not sel:
        return None
    colour = _method_styles(sel)
    methods = list(colour)
    fig, ax = plt.subplots(len(methods), 2, figsize=(10, 1.25 + 1.55 * len(methods)),
                           sharex="col", sharey=True, squeeze=False)
    bins = (np.linspace(0, 5, 26), np.linspace(0, 10, 26))
    for r in sel:
        row = methods.index(r.spec.label)
        pp = r.scores.per_pair
        ok = pp["success_5m_10deg"].to_numpy()
        w = np.full(ok.sum(), 100.0 / max(len(pp), 1))
        for col, key in enumerate(("rte_m", "rre_deg")):
            a = ax[row, col]
            kw = {"color": colour[r.spec.label], "linestyle": _dash(r), "linewidth": 1.5}
            if r.spec.protocol != "official":
                a.hist(pp[key][ok], bins=bins[col], weights=w, color=kw["color"], alpha=0.25)
            a.hist(pp[key][ok], bins=bins[col], weights=w, histtype="step", **kw)
    for row, label in enumerate(methods):
        ax[row, 0].set_ylabel(f"{label}\n% of pairs", fontsize=9)
    ax[-1, 0].set_xlabel("RTE (m)")
    ax[-1, 1].set_xlabel("RRE (deg)")
    protocols = list(dict.fromkeys(r.spec.protocol for r in sel))
    handles = [(Line2D([], [], color="0.3", linestyle="--" if p == "official" else "-"),
                f"{p} protocol") for p in protocols]
    return finish_figure(fig, ax, "Fig. 8: error histograms (successful pairs, RTE < 5 m and "
                         "RRE < 10°)", path, fig_legend=handles)
