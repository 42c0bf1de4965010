"""The robustness leaderboard of a leaderboard folder: its rows on the clean test set against
the same rows on every derived set of ``<folder>/robust/<set>/`` (each a leaderboard folder of
scored results, written by ``benchmark/run.py --preset robust`` or by a submission), as
``robustness.csv``, ``robustness.md`` and ``fig_robustness.png``.

Per row (method and protocol, or submission), corruption and severity: the success rate
(RTE < 5 m and RRE < 10 deg) and the accuracy (2 m, 5 deg) with their bootstrap 95 %
intervals, and the **resilience rate** ``RR = succ(corrupted) / succ(clean)`` against the same
row on the clean set (Robo3D's; above 1 where the set is easier, as the 2 m and 5 m pose
ranges are). Per family its mean, ``mRR``, over the family's corruptions and severities.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..eval.results import load_entries, read_run
from ..safewrite import atomic_text
from .escape import csv_cells, md_label
from .rows import legend_label, rows_of

__all__ = ["FIGURE", "robustness_frame", "write_robustness", "family_summary", "summary_text"]

FIGURE = "fig_robustness.png"
FAMILY_ORDER = ("pose", "lidar", "image", "extrinsic")


def _rows(folder: Path) -> tuple[list, dict]:
    run = read_run(folder)
    results, _ = rows_of(load_entries(folder), run.get("test_set"), run.get("protocol"))
    return results, run


def robustness_frame(folder: str | Path) -> pd.DataFrame:
    """One row per (leaderboard row, derived set): the measures of the module doc (empty
    without derived sets)."""
    folder = Path(folder)
    root = folder / "robust"
    if not root.is_dir() or not (folder / "results.json").is_file():
        return pd.DataFrame()
    clean_rows, _ = _rows(folder)
    clean = {r.spec.name: r for r in clean_rows}
    out = []
    for d in sorted(p for p in root.iterdir() if (p / "results.json").is_file()):
        results, run = _rows(d)
        der = run.get("derivation") or {}
        for r in results:
            c = clean.get(r.spec.name)
            p, a = r.scores.summary["paper"], r.scores.summary["all_pairs"]
            base = c.scores.summary["paper"]["success_rate"] if c else float("nan")
            out.append({
                "method": r.spec.label, "legend": legend_label(r), "method id": r.spec.name,
                "protocol": r.spec.protocol, "source": r.spec.source,
                "family": der.get("family", ""), "corruption": der.get("corruption", d.name),
                "severity": der.get("severity", 0), "level": der.get("level", ""),
                "set": d.name, "succ. rate (5 m, 10°)": p["success_rate"],
                "succ. 95% CI low": p["success_rate_ci95"][0],
                "succ. 95% CI high": p["success_rate_ci95"][1],
                "acc. (2 m, 5°)": a["accuracy"], "acc. 95% CI low": a["accuracy_ci95"][0],
                "acc. 95% CI high": a["accuracy_ci95"][1],
                "clean succ. rate": base,
                "resilience (succ. / clean)": p["success_rate"] / base if base > 0 else np.nan,
                "pairs": r.scores.summary["n_pairs"], "test_set": run.get("test_set", "")})
    df = pd.DataFrame(out)
    if len(df):
        fam = {f: i for i, f in enumerate(FAMILY_ORDER)}
        df = df.sort_values(["family", "corruption", "severity"], kind="stable",
                            key=lambda s: s.map(fam) if s.name == "family" else s)
    return df.reset_index(drop=True)


def family_summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per row: its clean success rate and per family the mean resilience (mRR) and the
    worst set."""
    rows = []
    for _, g in df.groupby("method id", sort=False):
        r = {"method": g["method"].iloc[0], "protocol": g["protocol"].iloc[0],
             "clean succ. (5 m, 10°)": g["clean succ. rate"].iloc[0]}
        for fam in FAMILY_ORDER:
            f = g[g["family"] == fam]
            r[f"{fam} mRR"] = float(f["resilience (succ. / clean)"].mean()) if len(f) else np.nan
        worst = g.loc[g["succ. rate (5 m, 10°)"].idxmin()]
        r["worst set"] = f"{worst['corruption']} s{worst['severity']}"
        r["worst succ."] = worst["succ. rate (5 m, 10°)"]
        rows.append(r)
    return pd.DataFrame(rows)


def _column(df: pd.DataFrame) -> pd.Series:
    """A row's column title in the per-set table: its label, ``(official)`` where it is."""
    return df["method"].map(md_label) + (" (" + df["protocol"] + ")").where(
        df["protocol"] != "corrected", "")


def summary_text(summary: pd.DataFrame) -> pd.DataFrame:
    """:func:`family_summary` as text: rates in %, resilience rates with 2 decimals."""
    return summary.assign(**{
        "clean succ. (5 m, 10°)": summary["clean succ. (5 m, 10°)"].map(_pct),
        **{f"{f} mRR": summary[f"{f} mRR"].map(_rr) for f in FAMILY_ORDER},
        "worst succ.": summary["worst succ."].map(_pct)})


def _pct(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{100 * x:.1f} %"


def _rr(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{x:.2f}"


def write_robustness(folder: str | Path) -> list[Path]:
    """``robustness.csv``, ``robustness.md`` and the figure of ``folder`` (removed where it has
    no derived set)."""
    folder = Path(folder)
    paths = [folder / "robustness.csv", folder / "robustness.md", folder / FIGURE]
    df = robustness_frame(folder)
    if not len(df):
        for p in paths:
            p.unlink(missing_ok=True)
        return []
    atomic_text(paths[0], csv_cells(df.drop(columns=["legend"])).to_csv(
        index=False, float_format="%.6g"))
    summary = family_summary(df)
    shown = summary_text(summary).assign(method=summary["method"].map(md_label))
    wide = df.assign(col=_column(df))
    pivot = wide.pivot_table(index=["family", "corruption", "severity", "level"], columns="col",
                             values="succ. rate (5 m, 10°)", sort=False, aggfunc="first")
    pivot = pivot[list(dict.fromkeys(wide["col"]))].map(_pct).reset_index()
    clean = dict(zip(_column(summary), summary["clean succ. (5 m, 10°)"]))
    head = pd.DataFrame([{"family": "clean", "corruption": "", "severity": 0, "level": "",
                          **{c: _pct(clean.get(c, np.nan)) for c in pivot.columns[4:]}}])
    per_set = pd.concat([head, pivot.astype({"severity": int})], ignore_index=True)
    n_sets = df["set"].nunique()
    text = (f"# Robustness: {folder.name}\n\n"
            f"Every row of this folder on {n_sets} derived test sets (the clean test set under "
            "one corruption at one severity, frozen like it: docs/ROBUSTNESS.md), with the "
            "same networks. **mRR**: the mean resilience rate, success on the corrupted set / "
            "success on the clean one, over a family's corruptions and severities (above 1: "
            "the set is easier, as the 2 m and 5 m pose ranges are); `worst set`: where the "
            "row registers least. Intervals (bootstrap 95 % over the test pairs), accuracy "
            "at 2 m / 5° and every resilience rate: [robustness.csv](robustness.csv). "
            f"Figure: [{FIGURE}]({FIGURE}).\n\n"
            + shown.to_markdown(index=False, disable_numparse=True)
            + "\n\nSuccess rate (5 m, 10°) per set:\n\n"
            + per_set.to_markdown(index=False, disable_numparse=True) + "\n")
    atomic_text(paths[1], text)
    _figure(df, paths[2])
    return paths


def _figure(df: pd.DataFrame, path: Path) -> Path:
    """Success against severity (0: the clean set) per corruption, a line per row (dashed:
    official protocol)."""
    import matplotlib.pyplot as plt

    from ..plotting import finish_figure

    corrs = list(dict.fromkeys(df["corruption"]))
    ncol = min(4, len(corrs))
    nrow = int(np.ceil(len(corrs) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.0 * ncol, 2.4 * nrow), squeeze=False,
                             sharey=True)
    clean = dict(zip(df["method id"], df["clean succ. rate"]))
    styles: dict[str, dict] = {}
    handles: dict[str, object] = {}
    for i, c in enumerate(corrs):
        ax = axes[i // ncol][i % ncol]
        g = df[df["corruption"] == c]
        for mid, h in g.groupby("method id", sort=False):
            style = styles.setdefault(mid, dict(
                color=f"C{len(styles) % 10}",
                ls="-" if h["protocol"].iloc[0] == "corrected" else "--"))
            y = np.array([clean.get(mid, np.nan), *h["succ. rate (5 m, 10°)"]]) * 100
            (line,) = ax.plot([0, *h["severity"]], y, marker="o", ms=3, **style)
            handles.setdefault(h["legend"].iloc[0], line)
        ax.set_title(f"{g['family'].iloc[0]}: {c}", fontsize=9)
        ax.set_xticks([0, 1, 2, 3])
        if i // ncol == nrow - 1:
            ax.set_xlabel("severity (0: clean)", fontsize=8)
        if i % ncol == 0:
            ax.set_ylabel("succ. (5 m, 10°) %", fontsize=8)
    for j in range(len(corrs), nrow * ncol):
        axes[j // ncol][j % ncol].set_visible(False)
    return finish_figure(fig, [a for row in axes for a in row if a.get_visible()],
                         "Success rate against severity, per corruption", path,
                         ylim=(0, 100), fig_legend=[(h, lab) for lab, h in handles.items()])
