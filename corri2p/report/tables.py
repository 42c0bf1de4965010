"""The paper's tables from scored rows: a full, machine-readable CSV and a headline Markdown
table of at most 10 columns each.

Every table is a :class:`Table`: ``csv`` (every column, plain numbers, one column per value),
``md`` (what a reader compares, formatted with fixed precision and no scientific notation) and
``note`` (what its columns mean). The protocol (dataset, perturbation, image size, points,
profile, evaluation protocol) is stated once above each Markdown table, not per row; the CSV
keeps it per row.

Headline accuracy columns (Tables I-III), the paper's own: success rate (RTE < 5 m and
RRE < 10 deg, all pairs in the denominator), accuracy (RTE < 2 m and RRE < 5 deg), RTE / RRE
mean ± std over the successful pairs beside the paper's numbers, the median RTE / RRE over all
pairs, and the pairs without a pose (no estimate, rejected or malformed). The all-pairs means,
which a few failed pairs dominate (1e15 m for a wild estimate), and the bootstrap 95 %
intervals of both rates stay in the CSV.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..metrics.seeds import SeedSpread
from .rows import MethodResult
from .seeds import spread_text

__all__ = ["TABLES", "Table", "build_tables", "fmt_num", "fmt_pm", "fmt_pct", "card"]

TABLES = {
    "table1_registration": "Table I: registration accuracy",
    "table2_sampling": "Table II: sampling strategies (IMG / PC)",
    "table3_density": "Table III: point density",
    "table4_efficiency": "Table IV: efficiency",
    "table5_overlap": "Table V: overlap detection",
}
EVALUATIONS = {"corrected": "corrected (this suite's)",
               "official": "official (the official code's)"}
BIG = 1000.0  # medians beyond this print as "> 1000"


@dataclass
class Table:
    name: str
    csv: pd.DataFrame
    md: pd.DataFrame
    note: str


# --- formatting -------------------------------------------------------------------------------

def _finite(x: Any) -> bool:
    return x is not None and isinstance(x, (int, float, np.number)) and bool(np.isfinite(x))


def fmt_num(x: Any, digits: int = 2, big: float = BIG) -> str:
    """Fixed ``digits`` decimals; ``> big`` beyond ``big``; ``n/a`` when not finite."""
    if not _finite(x):
        return "n/a"
    return f"> {big:g}" if abs(float(x)) > big else f"{float(x):.{digits}f}"


def fmt_pm(mean: Any, std: Any, digits: int = 2) -> str:
    """``mean ± std`` (fixed decimals; ``n/a`` without a finite mean)."""
    if not _finite(mean):
        return "n/a"
    return f"{fmt_num(mean, digits)} ± {fmt_num(std, digits)}"


def fmt_pct(x: Any, digits: int = 1) -> str:
    return f"{100 * float(x):.{digits}f} %" if _finite(x) else "n/a"


def _paper(paper: dict[str, Any], key: str) -> tuple[float, float]:
    v = paper.get(key) if paper else None
    return (float(v[0]), float(v[1])) if v else (float("nan"), float("nan"))


def card(protocol: dict[str, Any], points: str | None = None,
         evaluations: Sequence[str] = ("corrected",)) -> str:
    """The protocol, stated once above a table (``evaluations``: the evaluation protocols of
    its rows; more than one gets a ``protocol`` column)."""
    pts = points or f"{protocol.get('points')} stored per cloud"
    ev = sorted(set(evaluations), key=lambda p: (p != "corrected", p)) or ["corrected"]
    if len(ev) == 1:
        evaluation = f"{EVALUATIONS.get(ev[0], ev[0])}; docs/METHODS.md"
    else:
        evaluation = ("per row (`protocol`: " + ", ".join(EVALUATIONS.get(e, e) for e in ev)
                      + "; docs/METHODS.md \"Two protocols\")")
    return (f"**Protocol**: dataset `{protocol['dataset']}` · perturbation "
            f"{protocol['perturbation']} · image {protocol['image']} · points {pts} · profile "
            f"`{protocol['profile']}` · evaluation {evaluation}.")


def paper_numbers(r: MethodResult, rows: Sequence[MethodResult], group: str) -> dict[str, Any]:
    """The paper's numbers for row ``r`` of a table of ``rows``: beside the method's official
    row, or beside its corrected row when the table has no official row of it."""
    if r.spec.protocol == "official":
        return r.spec.paper
    base = r.spec.name.partition("@")[0]
    has_official = any(o.spec.protocol == "official" and o.spec.name.partition("@")[0] == base
                       and group in o.spec.groups for o in rows)
    return {} if has_official else r.spec.paper


# --- accuracy tables (I-III) ------------------------------------------------------------------

def _accuracy_csv(r: MethodResult, paper: dict[str, Any]) -> dict[str, Any]:
    s = r.scores.summary
    p, a = s["paper"], s["all_pairs"]
    prte, prre = _paper(paper, "rte"), _paper(paper, "rre")
    return {
        "succ. rate (5 m, 10°)": p["success_rate"],
        "succ. rate 95% CI low": p["success_rate_ci95"][0],
        "succ. rate 95% CI high": p["success_rate_ci95"][1],
        "acc. (2 m, 5°)": a["accuracy"],
        "acc. 95% CI low": a["accuracy_ci95"][0],
        "acc. 95% CI high": a["accuracy_ci95"][1],
        "RTE succ. mean (m)": p["rte_mean"], "RTE succ. std (m)": p["rte_std"],
        "RRE succ. mean (deg)": p["rre_mean"], "RRE succ. std (deg)": p["rre_std"],
        "paper RTE mean (m)": prte[0], "paper RTE std (m)": prte[1],
        "paper RRE mean (deg)": prre[0], "paper RRE std (deg)": prre[1],
        "RTE median all (m)": s["rte_median"], "RRE median all (deg)": s["rre_median"],
        "RTE all mean (m)": a["rte_mean"], "RTE all std (m)": a["rte_std"],
        "RRE all mean (deg)": a["rre_mean"], "RRE all std (deg)": a["rre_std"],
        "RRE geodesic all mean (deg)": s["rre_geodesic_mean"],
        "pairs": s["n_pairs"], "no pose": s["n_missing"],
    }


def _accuracy_md(c: dict[str, Any], median_one_col: bool) -> dict[str, str]:
    prte = fmt_pm(c["paper RTE mean (m)"], c["paper RTE std (m)"])
    prre = fmt_pm(c["paper RRE mean (deg)"], c["paper RRE std (deg)"])
    out = {
        "succ. (5 m, 10°)": fmt_pct(c["succ. rate (5 m, 10°)"]),
        "acc. (2 m, 5°)": fmt_pct(c["acc. (2 m, 5°)"]),
        "RTE succ. (m)": fmt_pm(c["RTE succ. mean (m)"], c["RTE succ. std (m)"]),
        "RRE succ. (°)": fmt_pm(c["RRE succ. mean (deg)"], c["RRE succ. std (deg)"]),
        "paper RTE m / RRE °": "" if prte == "n/a" else f"{prte} / {prre}",
    }
    med_t, med_r = fmt_num(c["RTE median all (m)"]), fmt_num(c["RRE median all (deg)"])
    if median_one_col:
        out["median RTE / RRE all"] = f"{med_t} m / {med_r}°"
    else:
        out["median RTE all (m)"], out["median RRE all (°)"] = med_t, med_r
    out["no pose"] = f"{c['no pose']} / {c['pairs']}"
    return out


def _protocol_cols(r: MethodResult, protocol: dict[str, Any]) -> dict[str, Any]:
    return {"dataset": protocol["dataset"], "perturbation": protocol["perturbation"],
            "points": r.attrs.get("num_points", protocol.get("points")),
            "image": protocol["image"], "profile": protocol["profile"],
            "evaluation": r.spec.protocol}


def _seed_csv(s: SeedSpread | None) -> dict[str, Any]:
    nan = float("nan")
    return {"seeds": " ".join(map(str, s.seeds)) if s else "",
            "succ. rate seed mean": s.mean if s else nan,
            "succ. rate seed sd": s.sd if s else nan,
            "succ. rate seed min": s.low if s else nan,
            "succ. rate seed max": s.high if s else nan,
            "succ. rate pooled 95% CI low": s.pooled_ci_low if s else nan,
            "succ. rate pooled 95% CI high": s.pooled_ci_high if s else nan}


def _accuracy_table(name: str, results: Sequence[MethodResult], protocol: dict[str, Any],
                    group: str, lead: Callable[[MethodResult], tuple[dict, dict]],
                    median_one_col: bool, sort: str | None = None,
                    seeds: dict[str, SeedSpread] | None = None) -> Table:
    """``lead(r)`` gives the leading (CSV, Markdown) columns of a row; ``seeds``: the success
    rate's spread over training seeds of the rows that have one, by row name."""
    seeds = seeds or {}
    with_seeds = any(r.spec.name in seeds for r in results if group in r.spec.groups)
    csv_rows, md_rows = [], []
    rows = [r for r in results if group in r.spec.groups]
    mixed = len({r.spec.protocol for r in rows}) > 1 or group == "table1"
    for r in rows:
        paper = paper_numbers(r, rows, group).get(protocol["paper_key"], {})
        if group != "table1":
            paper = paper.get(group, {})
        lead_csv, lead_md = lead(r)
        c = _accuracy_csv(r, paper)
        csv_rows.append({**lead_csv, "protocol": r.spec.protocol, **c,
                         **(_seed_csv(seeds.get(r.spec.name)) if with_seeds else {}),
                         "method id": r.spec.name, "source": r.spec.source,
                         "network": r.spec.network, **_protocol_cols(r, protocol)})
        if mixed:
            lead_md = {**lead_md, "protocol": r.spec.protocol}
        md = _accuracy_md(c, median_one_col)
        if any(o.spec.network for o in rows):
            md["network"] = r.spec.network
        if with_seeds:
            sp = seeds.get(r.spec.name)
            md["succ. over training seeds"] = spread_text(sp) if sp else ""
        md_rows.append({**lead_md, **md})
    csv, md = pd.DataFrame(csv_rows), pd.DataFrame(md_rows)
    if sort and len(csv):
        order = np.argsort(csv[sort].to_numpy(), kind="stable")
        csv, md = csv.iloc[order], md.iloc[order]
    note = ("`succ.`: RTE < 5 m and RRE < 10° over all test pairs (the paper's success rate); "
            "`acc.`: RTE < 2 m and RRE < 5°; RTE / RRE mean ± std over the successful pairs "
            "(the paper's Table I columns), beside the CorrI2P paper's numbers on the real "
            "dataset (beside the `official` row of a method that has one); medians over all "
            "pairs; `no pose`: pairs without an estimate (none, "
            "rejected or malformed); `network`: the shipped zoo's network (`zoo`) or one "
            "trained by this run, and its training steps. The CSV adds the bootstrap 95 % "
            "intervals of both rates and the all-pairs means (official code), which failed pairs "
            "dominate.")
    if with_seeds:
        note += (" `succ. over training seeds`: the same method with its network trained at "
                 "other seeds (same config and budget): the mean ± sd of the seeds' success "
                 "rates, their range, and the pooled rate's bootstrap 95 % interval over the "
                 "test pairs ([seeds.md](seeds.md)); the row's own numbers are seed "
                 f"{'/'.join(sorted({str(s.seeds[0]) for s in seeds.values()}))}'s.")
    return Table(name, csv, md, note)


def _table1(results: Sequence[MethodResult], protocol: dict[str, Any],
            seeds: dict[str, SeedSpread] | None = None) -> Table:
    return _accuracy_table("table1_registration", results, protocol, "table1",
                           lambda r: ({"method": r.spec.label}, {"method": r.spec.label}),
                           median_one_col=False, seeds=seeds)


def _table2(results: Sequence[MethodResult], protocol: dict[str, Any]) -> Table:
    def lead(r: MethodResult) -> tuple[dict, dict]:
        t = r.spec.table.get("table2", {})
        d = {"IMG": t.get("img"), "PC": t.get("pc")}
        return {**d, "method": r.spec.label}, d

    return _accuracy_table("table2_sampling", results, protocol, "table2", lead,
                           median_one_col=True)


def _table3(results: Sequence[MethodResult], protocol: dict[str, Any]) -> Table:
    def lead(r: MethodResult) -> tuple[dict, dict]:
        t = r.spec.table.get("table3", {})
        n, k, pn = r.attrs.get("num_points"), t.get("k"), t.get("paper_points")
        return ({"# points": n, "kNN k": k, "paper # points": pn, "method": r.spec.label},
                {"# points (paper)": f"{n} ({pn})" if pn else f"{n}",
                 "kNN k": "" if k is None else str(k)})

    return _accuracy_table("table3_density", results, protocol, "table3", lead,
                           median_one_col=True, sort="# points")


# --- Table IV: efficiency ---------------------------------------------------------------------

def _table4(results: Sequence[MethodResult], protocol: dict[str, Any]) -> Table:
    csv_rows, md_rows = [], []
    rows = [r for r in results if "table4" in r.spec.groups]
    mixed = len({r.spec.protocol for r in rows}) > 1
    for r in rows:
        a, s = r.attrs, r.scores.summary
        paper = paper_numbers(r, rows, "table4").get("kitti", {}).get("table4", {})

        def num(key: str, scale: float = 1.0, a: dict = a) -> float:
            return float(a[key]) * scale if key in a else float("nan")

        c = {"method": r.spec.label, "network size (MB)": num("size_mb"),
             "parameters (M)": num("num_params", 1e-6), "FLOPs (G)": num("gflops"),
             # torch's counter counts a multiply-add as 2 FLOPs; the paper's figure matches MACs
             "MACs (G)": num("gflops", 0.5), "peak memory (MB)": num("peak_memory_mb"),
             "inference (ms)": 1e3 * s.get("time_net_s", float("nan")),
             "pose estimation (s)": s.get("time_solver_s", float("nan")),
             "device": a.get("device", ""),
             "paper size (MB)": paper.get("size_mb"), "paper FLOPs (G)": paper.get("gflops"),
             "paper inference (ms)": paper.get("infer_ms"), "paper pose (s)": paper.get("pose_s"),
             "method id": r.spec.name, "source": r.spec.source, **_protocol_cols(r, protocol)}
        csv_rows.append(c)

        def both(ours: float, theirs: Any, digits: int) -> str:
            p = f" ({float(theirs):g})" if theirs is not None else ""
            return fmt_num(ours, digits, 1e9) + p

        md_rows.append({
            "method": c["method"], **({"protocol": r.spec.protocol} if mixed else {}),
            "size MB (paper)": both(c["network size (MB)"], paper.get("size_mb"), 2),
            "GFLOPs (paper)": both(c["FLOPs (G)"], paper.get("gflops"), 3),
            "inference ms (paper)": both(c["inference (ms)"], paper.get("infer_ms"), 2),
            "pose s (paper)": both(c["pose estimation (s)"], paper.get("pose_s"), 4),
            "parameters (M)": fmt_num(c["parameters (M)"], 3, 1e9),
            "peak memory (MB)": fmt_num(c["peak memory (MB)"], 1, 1e9),
            "device": c["device"]})
    note = ("Ours on the device named, the paper's (in brackets) on a GPU at its own profile. "
            "Size: float32 parameters and buffers (MiB); FLOPs by "
            "`torch.utils.flop_counter` at batch 1 (a multiply-add counts 2; the CSV adds MACs); "
            "inference: mean network time per test pair; pose: mean solver time per pair; "
            "peak memory: of one forward pass (docs/METHODS.md).")
    return Table("table4_efficiency", pd.DataFrame(csv_rows), pd.DataFrame(md_rows), note)


# --- Table V: overlap detection ---------------------------------------------------------------

def _table5(results: Sequence[MethodResult], protocol: dict[str, Any]) -> Table:
    csv_rows, md_rows = [], []
    rows = [r for r in results if "table5" in r.spec.groups]
    mixed = len({r.spec.protocol for r in rows}) > 1
    for r in rows:
        t = r.spec.table.get("table5", {})
        for side in ("pc", "img"):
            label = t.get(side)
            key = f"overlap_{side}"
            if label is None or key not in r.scores.summary:
                continue
            o = r.scores.summary[key]
            paper = paper_numbers(r, rows, "table5").get("kitti", {}).get("table5", {}).get(side)
            p = paper or (float("nan"),) * 3
            csv_rows.append({"side": side.upper(), "method": label, "recall": o["recall"],
                             "precision": o["precision"], "F2": o["f2"],
                             "paper recall": p[0], "paper precision": p[1], "paper F2": p[2],
                             "method id": r.spec.name, "source": r.spec.source,
                             **_protocol_cols(r, protocol)})
            md_rows.append({"side": side.upper(), "method": label,
                            **({"protocol": r.spec.protocol} if mixed else {}),
                            "recall": fmt_num(o["recall"], 3), "precision":
                            fmt_num(o["precision"], 3), "F2": fmt_num(o["f2"], 3),
                            "paper recall": fmt_num(p[0], 3).replace("n/a", ""),
                            "paper precision": fmt_num(p[1], 3).replace("n/a", ""),
                            "paper F2": fmt_num(p[2], 3).replace("n/a", "")})
    csv, md = pd.DataFrame(csv_rows), pd.DataFrame(md_rows)
    if len(csv):
        order = csv.sort_values(["side", "method", "evaluation"],
                                ascending=[False, True, True]).index
        csv, md = csv.loc[order], md.loc[order]
    note = ("Per point (PC) and per output-grid cell (IMG): recall, precision and F2 of the "
            "predicted overlap against the ground-truth overlap, averaged over test pairs; the "
            "paper's numbers on KITTI beside.")
    return Table("table5_overlap", csv, md, note)


def build_tables(results: Sequence[MethodResult], protocol: dict[str, Any],
                 seeds: dict[str, SeedSpread] | None = None) -> list[Table]:
    """Every table of ``results`` (rows of no table give an empty table); ``seeds``: Table I's
    success rates over training seeds, by row name (:mod:`.seeds`)."""
    return [_table1(results, protocol, seeds)] + [
        f(results, protocol) for f in (_table2, _table3, _table4, _table5)]
