"""The README's results block, generated from the leaderboards: never typed by hand.

The block sits between the markers :data:`BEGIN` and :data:`END` in ``README.md``; the harness
rewrites it whenever it writes a leaderboard of the suite's own folder, and
``tests/test_report.py`` fails when the committed README differs from what the committed
leaderboards give.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..eval.results import load_entries, read_run
from ..textblock import replace_block
from .claims import check_claims, summary_line
from .escape import md_label, md_text
from .page import UNREADABLE
from .robustness import family_summary
from .rows import rows_of
from .seeds import spread_text, success_spreads
from .tables import fmt_num, fmt_pct

__all__ = ["BEGIN", "END", "results_block", "update_readme"]

BEGIN = "<!-- results:begin (generated from leaderboards/ by benchmark/run.py; do not edit) -->"
END = "<!-- results:end -->"


def _folder_block(folder: Path, rel: str) -> list[str]:
    run = read_run(folder)
    entries = load_entries(folder)
    protocol = run.get("protocol") or {}
    results, _ = rows_of(entries, run.get("test_set"), run.get("protocol"))
    rows = [r for r in results if "table1" in r.spec.groups]
    if not rows:
        return [f"**[{folder.name}]({rel}/README.md)**: no Table I method in its run.", ""]
    n_pairs = rows[0].scores.summary["n_pairs"]
    lines = [f"**[{folder.name}]({rel}/README.md)** (Table I; {n_pairs} test pairs, image "
             f"{protocol.get('image')}, profile `{protocol.get('profile')}`):", "",
             "| method | protocol | network | succ. (5 m, 10°) | acc. (2 m, 5°) | "
             "RTE / RRE succ. | median RTE / RRE all |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        s = r.scores.summary
        p, a = s["paper"], s["all_pairs"]
        succ = (f"{fmt_num(p['rte_mean'])} m / {fmt_num(p['rre_mean'])}°"
                if p["success_rate"] > 0 else "n/a")
        label = md_label(r.spec.label)
        lines.append(f"| {label} | {r.spec.protocol} | {r.spec.network or 'n/a'} | "
                     f"{fmt_pct(p['success_rate'])} | "
                     f"{fmt_pct(a['accuracy'])} | {succ} | {fmt_num(s['rte_median'])} m / "
                     f"{fmt_num(s['rre_median'])}° |")
    lines.append("")
    shown = {r.spec.name for r in results}
    seeds = success_spreads([e for e in entries if e.name in shown])
    seeded = [r for r in rows if r.spec.name in seeds]
    if seeded:
        lines += [f"Over training seeds ([{rel}/seeds.md]({rel}/seeds.md)), succ. (5 m, 10°): "
                  + "; ".join(f"{md_label(r.spec.label)} ({r.spec.protocol}) "
                              f"{spread_text(seeds[r.spec.name])}" for r in seeded) + ".", ""]
    robust = folder / "robustness.csv"
    if robust.is_file() and robust.stat().st_size > 1:
        summary = family_summary(pd.read_csv(robust))
        fams = [c for c in summary.columns if c.endswith(" mRR")]
        lines += [f"Robustness ([{rel}/robustness.md]({rel}/robustness.md); mRR: corrupted / "
                  "clean success, per family): " + "; ".join(
                      f"{md_label(r['method'])} ({r['protocol']}) " + ", ".join(
                          f"{c[:-4]} {r[c]:.2f}" for c in fams if pd.notna(r[c]))
                      for _, r in summary.iterrows()) + ".", ""]
    if (folder / "claims.md").is_file():
        verdicts = check_claims([e for e in entries if e.name in shown])
        held = [v for v in verdicts if v.verdict in ("holds", "reversed")]
        lines += [f"The paper's claims ([{rel}/claims.md]({rel}/claims.md)): "
                  f"{summary_line(verdicts)}"
                  + (": " + "; ".join(f"{md_text(v.claim.text)} ({v.protocol}): {v.verdict}"
                                      for v in held) if held else "") + ".", ""]
    return lines


def results_block(root: str | Path) -> str:
    """The block's text (markers included) from every leaderboard folder under ``root`` with
    scored results, in name order; folders made by older versions are listed by name."""
    root = Path(root)
    lines = [BEGIN, ""]
    older = []
    for d in sorted(p for p in root.iterdir() if p.is_dir() and p.name != "perf"):
        if not (d / "README.md").is_file():
            continue
        if (d / "results.json").is_file():
            try:
                lines += _folder_block(d, f"{root.name}/{d.name}")
            except UNREADABLE as e:  # one folder that does not read back breaks no other
                lines += [f"**{d.name}**: its results could not be read ({md_text(str(e))}).",
                          ""]
        else:
            older.append(d.name)
    if older:
        lines += ["Made by an older version of the suite (their own cards and tables): "
                  + ", ".join(f"[{n}]({root.name}/{n}/README.md)" for n in older) + ".", ""]
    lines += [f"Every table and figure: [{root.name}/index.html]({root.name}/index.html).", "",
              END]
    return "\n".join(lines)


def update_readme(readme: str | Path, root: str | Path) -> bool:
    """Rewrite the block of ``readme`` (if it has the markers); True when it changed."""
    return replace_block(readme, BEGIN, END, results_block(root))
