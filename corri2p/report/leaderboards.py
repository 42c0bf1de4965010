"""Leaderboards: the paper's tables (CSV + Markdown) and figures (PNG) from the scored
results of a leaderboard folder (:mod:`corri2p.eval.results`), never from a method's code.

``write_leaderboards(folder)`` reads ``results.json``, ``per_pair/`` and ``run.json`` and
writes every table, figure and index. Labels, row keys and the paper's numbers of the zoo come
from ``corri2p/report/zoo.yaml``; rows of methods outside the zoo use their own label, and
submitted rows are marked ``[submitted]``. Every table row states its protocol (dataset,
perturbation, points, image size, profile) and the paper's number beside ours where the paper
reports one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import jsonio
from ..errors import Corri2pError
from ..eval.results import Entry, load_entries, read_run
from ..eval.score import Scores
from ..plotting import finish_figure
from ..settings import leaderboards_dir

__all__ = ["RowSource", "MethodResult", "write_leaderboards", "write_root_index", "TABLES",
           "zoo_display"]

TABLES = {
    "table1_registration": "Table I: registration accuracy",
    "table2_sampling": "Table II: sampling strategies (IMG / PC)",
    "table3_density": "Table III: point density",
    "table4_efficiency": "Table IV: efficiency",
    "table5_overlap": "Table V: overlap detection",
}


@dataclass(frozen=True)
class RowSource:
    """What the tables know of a row: its name, label, groups, row keys (``table``) and the
    paper's numbers (``paper``), the last two from zoo.yaml."""

    name: str
    label: str
    groups: tuple[str, ...]
    table: dict[str, Any] = field(default_factory=dict)
    paper: dict[str, Any] = field(default_factory=dict)
    source: str = "method"


@dataclass
class MethodResult:
    spec: RowSource
    scores: Scores
    attrs: dict[str, Any] = field(default_factory=dict)  # predictions-file attributes
    predictions: Path | None = None


def zoo_display() -> dict[str, dict[str, Any]]:
    """``corri2p/report/zoo.yaml``: per zoo method, ``label``, ``rows`` and ``paper``."""
    import yaml

    path = Path(__file__).with_name("zoo.yaml")
    return yaml.safe_load(path.read_text()) or {}


def _results(entries: list[Entry], test_set: str | None) -> tuple[list[MethodResult], list[str]]:
    """The rows of ``entries`` in the zoo's order (then the others in theirs), and a note for
    each submission left out because it was made on another test set."""
    zoo = zoo_display()
    order = {name: i for i, name in enumerate(zoo)}
    entries = sorted(entries, key=lambda e: (e.source == "submission",
                                             order.get(e.name, len(order))))
    out, stale = [], []
    for e in entries:
        if test_set and e.test_set != test_set:
            stale.append(e.name)
            continue
        d = zoo.get(e.name, {}) if e.source == "method" else {}
        label = d.get("label", e.label)
        table = d.get("rows", {})
        if e.source == "submission":
            label = f"{e.label} [submitted]"
            table = {"table5": {"pc": label, "img": label}}
        elif not d:
            table = {"table5": {"pc": label, "img": label}}
        spec = RowSource(e.name, label, tuple(e.groups), table, d.get("paper", {}), e.source)
        pred = Path(e.predictions) if e.predictions else None
        out.append(MethodResult(spec, e.scores, e.attrs, pred))
    return out, stale


def _pm(mean: float, std: float) -> str:
    """``mean ± std`` with 2 decimals (scientific beyond 1e4: wild estimates of failed pairs)."""
    if not np.isfinite(mean):
        return "n/a"
    if max(abs(mean), abs(std)) >= 1e4:
        return f"{mean:.2e} ± {std:.2e}"
    return f"{mean:.2f} ± {std:.2f}"


def _round(x: Any, digits: int) -> Any:
    return round(float(x), digits) if x is not None else None


def _paper_pm(paper: dict[str, Any] | None, key: str) -> str:
    if not paper or key not in paper:
        return ""
    m, s = paper[key]
    return f"{m:.2f} ± {s:.2f}"


def _protocol(r: MethodResult, protocol: dict[str, Any]) -> dict[str, Any]:
    return {
        "dataset": protocol["dataset"],
        "perturbation": protocol["perturbation"],
        "points": r.attrs.get("num_points", protocol.get("points")),
        "image": protocol["image"],
        "profile": protocol["profile"],
    }


def _accuracy_cols(s: Scores) -> dict[str, Any]:
    p, a = s.summary["paper"], s.summary["all_pairs"]
    return {
        "RTE succ. (m)": _pm(p["rte_mean"], p["rte_std"]),
        "RRE succ. (deg)": _pm(p["rre_mean"], p["rre_std"]),
        "succ. rate (5 m, 10°)": round(p["success_rate"], 3),
        "RTE all (m)": _pm(a["rte_mean"], a["rte_std"]),
        "RRE all (deg)": _pm(a["rre_mean"], a["rre_std"]),
        "acc. (2 m, 5°)": round(a["accuracy"], 3),
        "RTE / RRE all median": f"{s.summary['rte_median']:.3g} m / "
                                f"{s.summary['rre_median']:.3g}°",
        "RRE geodesic all (deg)": round(s.summary["rre_geodesic_mean"], 2),
        "pairs": s.summary["n_pairs"],
        # CSV only (CSV_ONLY): bootstrap 95 % intervals of the two rates
        "succ. rate 95% CI low": round(p["success_rate_ci95"][0], 3),
        "succ. rate 95% CI high": round(p["success_rate_ci95"][1], 3),
        "acc. 95% CI low": round(a["accuracy_ci95"][0], 3),
        "acc. 95% CI high": round(a["accuracy_ci95"][1], 3),
    }


def _accuracy_table(results: Sequence[MethodResult], protocol: dict[str, Any], group: str,
                    lead: Any, sort: str | None = None) -> pd.DataFrame:
    """Rows of registration accuracy for the methods of ``group``: ``lead(spec)`` gives the
    leading columns; the paper's numbers come from ``spec.paper[dataset]`` (Table I) or
    ``spec.paper[dataset][group]`` (the ablation tables)."""
    rows = []
    for r in results:
        if group not in r.spec.groups:
            continue
        paper = r.spec.paper.get(protocol["paper_key"], {})
        if group != "table1":
            paper = paper.get(group, {})
        rows.append({**lead(r.spec), **_accuracy_cols(r.scores),
                     "paper RTE (m)": _paper_pm(paper, "rte"),
                     "paper RRE (deg)": _paper_pm(paper, "rre"), **_protocol(r, protocol)})
    df = pd.DataFrame(rows)
    return df.sort_values(sort) if sort and len(df) else df


def _table1(results: Sequence[MethodResult], protocol: dict[str, Any]) -> pd.DataFrame:
    return _accuracy_table(results, protocol, "table1", lambda s: {"method": s.label})


def _table2(results: Sequence[MethodResult], protocol: dict[str, Any]) -> pd.DataFrame:
    def lead(s: RowSource) -> dict[str, Any]:
        t = s.table.get("table2", {})
        return {"IMG": t.get("img"), "PC": t.get("pc"), "method": s.name}

    return _accuracy_table(results, protocol, "table2", lead)


def _table3(results: Sequence[MethodResult], protocol: dict[str, Any]) -> pd.DataFrame:
    points = {r.spec.name: r.attrs.get("num_points") for r in results}

    def lead(s: RowSource) -> dict[str, Any]:
        t = s.table.get("table3", {})
        return {"# points": points[s.name], "kNN k": t.get("k"),
                "paper # points": t.get("paper_points"), "method": s.name}

    return _accuracy_table(results, protocol, "table3", lead, sort="# points")


def _table4(results: Sequence[MethodResult], protocol: dict[str, Any]) -> pd.DataFrame:
    rows = []
    for r in results:
        if "table4" not in r.spec.groups:
            continue
        a = r.attrs
        paper = r.spec.paper.get("kitti", {}).get("table4", {})
        rows.append({
            "method": r.spec.label,
            "network size (MB)": _round(a.get("size_mb"), 2),
            "parameters (M)": round(a["num_params"] / 1e6, 2) if "num_params" in a else None,
            "FLOPs (G)": _round(a.get("gflops"), 3),
            # torch's counter counts a multiply-add as 2 FLOPs; the paper's figure matches MACs
            "MACs (G)": _round(a["gflops"] / 2, 3) if "gflops" in a else None,
            "peak memory (MB)": _round(a.get("peak_memory_mb"), 1),
            "inference (ms)": round(1e3 * r.scores.summary.get("time_net_s", float("nan")), 2),
            "pose estimation (s)": round(r.scores.summary.get("time_solver_s", float("nan")), 4),
            "device": a.get("device", "cpu"),
            "paper size (MB)": paper.get("size_mb"), "paper FLOPs (G)": paper.get("gflops"),
            "paper inference (ms)": paper.get("infer_ms"),
            "paper pose (s)": paper.get("pose_s"),
            **_protocol(r, protocol),
        })
    return pd.DataFrame(rows)


def _table5(results: Sequence[MethodResult], protocol: dict[str, Any]) -> pd.DataFrame:
    rows = []
    for r in results:
        if "table5" not in r.spec.groups:
            continue
        t = r.spec.table.get("table5", {})
        for side in ("pc", "img"):
            label = t.get(side)
            key = f"overlap_{side}"
            if label is None or key not in r.scores.summary:
                continue
            o = r.scores.summary[key]
            paper = r.spec.paper.get("kitti", {}).get("table5", {}).get(side)
            rows.append({"side": side.upper(), "method": label, "from": r.spec.name,
                         "recall": round(o["recall"], 3), "precision": round(o["precision"], 3),
                         "F2": round(o["f2"], 3),
                         "paper recall": paper[0] if paper else None,
                         "paper precision": paper[1] if paper else None,
                         "paper F2": paper[2] if paper else None, **_protocol(r, protocol)})
    df = pd.DataFrame(rows)
    return df.sort_values(["side", "method"], ascending=[False, True]) if len(df) else df


# columns of the CSV that the Markdown table leaves out (the CSV keeps every column)
CSV_ONLY = ("succ. rate 95% CI low", "succ. rate 95% CI high", "acc. 95% CI low",
            "acc. 95% CI high")


def _write_table(df: pd.DataFrame, out: Path, name: str, note: str = "") -> list[Path]:
    csv, md = out / f"{name}.csv", out / f"{name}.md"
    df.to_csv(csv, index=False)
    shown = df.drop(columns=[c for c in CSV_ONLY if c in df.columns])
    body = shown.to_markdown(index=False) if len(df) else "_no method of this table was run_"
    md.write_text(f"# {TABLES.get(name, name)}\n\n{note}{body}\n")
    return [csv, md]


def _fig_registration_recall(results: Sequence[MethodResult], path: Path) -> Path | None:
    import matplotlib.pyplot as plt

    sel = [r for r in results if "table1" in r.spec.groups]
    if not sel:
        return None
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for r in sel:
        c = r.scores.curves
        ax[0].plot(c["reg_rte_thresholds"], c["reg_recall_rte"], label=r.spec.label)
        ax[1].plot(c["reg_rre_thresholds"], c["reg_recall_rre"], label=r.spec.label)
    ax[0].set(xlabel="RTE threshold (m)", ylabel="registration recall", ylim=(0, 1.02))
    ax[1].set(xlabel="RRE threshold (deg)", ylabel="registration recall", ylim=(0, 1.02))
    return finish_figure(fig, ax, "Fig. 6: registration recall", path, legend=True)


def _fig_matching_recall(results: Sequence[MethodResult], path: Path) -> Path | None:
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
        ax[0].plot(c["match_tau1"], c["match_r_pair"], label=r.spec.label)
        ax[1].plot(c["match_tau1"], c["match_r_frag"][:, i2], label=r.spec.label)
        ax[2].plot(c["match_tau2"], c["match_r_frag"][i1, :], label=r.spec.label)
    ax[0].set(xlabel="τ1 inlier distance (cells)", ylabel="R_pair")
    ax[1].set(xlabel="τ1 inlier distance (cells)", ylabel=f"R_frag (τ2 = {TAU2_AT:g})")
    ax[2].set(xlabel="τ2 inlier ratio", ylabel=f"R_frag (τ1 = {TAU1_AT:g} cell)")
    return finish_figure(fig, ax, "Fig. 7a: feature-matching recall", path, legend=True,
                         ylim=(0, 1.02))


def _fig_histograms(results: Sequence[MethodResult], path: Path) -> Path | None:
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
                   label=r.spec.label, linewidth=1.5)
        ax[1].hist(pp["rre_deg"][ok], bins=np.linspace(0, 10, 26), weights=w, histtype="step",
                   label=r.spec.label, linewidth=1.5)
    ax[0].set(xlabel="RTE (m)", ylabel="% of test pairs")
    ax[1].set(xlabel="RRE (deg)", ylabel="% of test pairs")
    return finish_figure(fig, ax, "Fig. 8: error histograms (successful pairs, RTE < 5 m and "
                         "RRE < 10°)", path, legend=True)


def write_leaderboards(folder: str | Path, examples: int = 3) -> list[Path]:
    """Write every table, figure and index of the leaderboard folder ``folder`` from its
    scored results (see module doc); return the files written."""
    out = Path(folder)
    entries = load_entries(out)
    if not entries:
        raise Corri2pError(f"{out}: no scored results (results.json): run benchmark/run.py, or "
                           "submit predictions with benchmark/evaluate.py --submit")
    run = read_run(out)
    protocol = run.get("protocol") or {}
    if not protocol:
        raise Corri2pError(f"{out}: no run.json with the protocol")
    results, stale = _results(entries, run.get("test_set"))
    written: list[Path] = []
    note = (f"Protocol: {protocol['dataset']}, perturbation {protocol['perturbation']}, "
            f"image {protocol['image']}, profile `{protocol['profile']}`. "
            "`succ.`: mean ± std over pairs with RTE < 5 m and RRE < 10° (paper text); "
            "`all`: over all pairs, failures included (official code); "
            "paper columns: the CorrI2P paper's numbers on the real dataset.\n\n")
    builders = {"table1_registration": _table1, "table2_sampling": _table2,
                "table3_density": _table3, "table4_efficiency": _table4,
                "table5_overlap": _table5}
    for name, build in builders.items():
        written += _write_table(build(results, protocol), out, name, note)
    for fig in (_fig_registration_recall(results, out / "fig6_registration_recall.png"),
                _fig_matching_recall(results, out / "fig7_matching_recall.png"),
                _fig_histograms(results, out / "fig8_error_histograms.png")):
        if fig is not None:
            written.append(fig)
    test_file = Path(run["test_file"]) if run.get("test_file") else None
    if test_file is not None and test_file.is_file():
        from .examples import overlap_examples

        written += overlap_examples(results, test_file, out, examples)
    written.append(_write_index(out, written, protocol, results, run, stale))
    if out.resolve().parent == leaderboards_dir().resolve():  # a folder of the suite's index
        write_root_index(out.parent)
    return written


FIGURES = {
    "fig6_registration_recall.png": "Fig. 6: registration recall over RTE / RRE thresholds",
    "fig7_matching_recall.png": "Fig. 7a: feature-matching recall over τ1 / τ2",
    "fig8_error_histograms.png": "Fig. 8: RTE / RRE histograms",
    "fig9_overlap_examples.png": "Fig. 9: overlap detection on test pairs",
    "fig10_correspondences.png": "Fig. 10: 2D-3D correspondences on test pairs",
}


def _write_index(out: Path, written: list[Path], protocol: dict[str, Any],
                 results: Sequence[MethodResult], run: dict[str, Any], stale: list[str]
                 ) -> Path:
    names = {p.name for p in written}
    lines = [f"# Leaderboards: {protocol['dataset']} (profile `{protocol['profile']}`)", "",
             f"Protocol: perturbation {protocol['perturbation']}; image {protocol['image']}; "
             f"{protocol['points']} points per cloud. Methods: "
             + ", ".join(f"`{r.spec.name}`" for r in results if r.spec.source == "method")
             + ".", ""]
    submitted = [r for r in results if r.spec.source == "submission"]
    if submitted:
        lines += ["Submitted results (outside predictions files scored on this test set, "
                  "marked `[submitted]` in the tables; [submissions.json](submissions.json)): "
                  + ", ".join(f"{r.spec.label} (`{r.spec.name}`)" for r in submitted) + ".", ""]
    if stale:
        lines += [f"Left out: {', '.join(f'`{n}`' for n in stale)}, scored on another test set "
                  "than this run's (submit them again on this one).", ""]
    skipped = (run.get("skipped_frames") or {}).get("frames", [])
    if skipped:
        lines += [f"**{len(skipped)} frame(s) skipped by the prep** (bad input; the test set "
                  "lacks their pairs, and the next run retries them):", ""]
        lines += [f"- `{s['file']}`: {s['reason']}" for s in skipped] + [""]
    else:
        lines += ["Skipped frames: none.", ""]
    lines += ["## Tables", ""]
    for name, title in TABLES.items():
        if f"{name}.md" in names:
            lines.append(f"- [{title}]({name}.md) ([CSV]({name}.csv))")
    lines += ["", "## Figures", ""]
    for name, title in FIGURES.items():
        if name in names:
            lines.append(f"- [{title}]({name})")
    lines += ["", "## Per pair", "",
              "One CSV per method in [per_pair/](per_pair/): RTE, RRE, geodesic RRE, success "
              "flags, timings and overlap / matching scores of every test pair; every score in "
              "[results.json](results.json).", ""]
    net_over, meth_over = run.get("net_overrides") or {}, run.get("method_overrides") or {}
    if net_over or meth_over:
        lines += [f"## Overrides of the `{protocol['profile']}` profile", ""]
        lines += [f"- `net.{k}`: `{jsonio.dumps(v)}`" for k, v in sorted(net_over.items())]
        lines += [f"- `method.{k}`: `{jsonio.dumps(v)}`" for k, v in sorted(meth_over.items())]
        lines.append("")
    path = out / "README.md"
    path.write_text("\n".join(lines))
    return path


def write_root_index(root: Path) -> Path:
    """``leaderboards/README.md``: one line per dataset folder and the perf tables."""
    lines = ["# Leaderboards", "",
             "Written by `python benchmark/run.py` (tables and figures of the CorrI2P paper per "
             "dataset) and `python benchmark/perf.py` (speed and size benchmarks).", ""]
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        if (d / "README.md").exists() and d.name != "perf":
            lines.append(f"- [{d.name}]({d.name}/README.md)")
    perf = root / "perf"
    if perf.is_dir():
        lines += ["", "## Performance", ""]
        lines += [f"- [{p.stem}](perf/{p.name})" for p in sorted(perf.glob("*.md"))]
    (root / "README.md").write_text("\n".join(lines) + "\n")
    return root / "README.md"
