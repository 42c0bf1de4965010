"""Leaderboards: the paper's tables (CSV + Markdown, :mod:`.tables`), figures (PNG,
:mod:`.figures`, :mod:`.examples`), the folder's card and the page, from the scored results of
a leaderboard folder (:mod:`corri2p.eval.results`), never from a method's code.

``write_leaderboards(folder)`` reads ``results.json``, ``per_pair/`` and ``run.json`` and
writes every table, figure and index; under the suite's own ``leaderboards/`` it also rewrites
the root index, the page (``leaderboards/index.html``, :mod:`.page`) and the README's results
block (:mod:`.readme`); any other folder gets a page of its own (``folder/index.html``).
Labels, row keys and the paper's numbers of the shipped methods come from
``corri2p/report/paper.yaml``; rows of other methods use their own label, and submitted rows
are marked ``[submitted]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .. import jsonio
from ..errors import Corri2pError
from ..eval.results import load_entries, read_run
from ..locks import folder_lock
from ..safewrite import atomic_text
from ..settings import leaderboards_dir
from .claims import write_claims
from .escape import csv_cells, md_label
from .figures import FIGURES, fig_histograms, fig_matching_recall, fig_registration_recall
from .robustness import FIGURE as ROBUST_FIGURE
from .robustness import write_robustness
from .rows import MethodResult, rows_of
from .seeds import success_spreads, write_seeds
from .tables import TABLES, Table, build_tables, card

__all__ = ["write_leaderboards", "write_root_index", "write_table", "TABLES", "FIGURES"]


def _points_card(table: Table, protocol: dict[str, Any]) -> str | None:
    """The points of a table's rows, when they agree (``4096 of 8192 stored``)."""
    seen = set(table.csv["points"]) if "points" in table.csv else set()
    stored = protocol.get("points")
    if len(seen) == 1:
        n = next(iter(seen))
        return f"{n} of {stored} stored" if n != stored else f"{n}"
    return f"per row (of {stored} stored)" if seen else None


def write_table(table: Table, out: Path, protocol: dict[str, Any]) -> list[Path]:
    """``<name>.csv`` (every column, 6 significant digits) and ``<name>.md`` (the protocol
    card, the headline columns, the note)."""
    csv, md = out / f"{table.name}.csv", out / f"{table.name}.md"
    atomic_text(csv, csv_cells(table.csv).to_csv(index=False, float_format="%.6g"))
    title = TABLES.get(table.name, table.name)
    if len(table.md):
        shown = table.md.map(lambda v: v.replace("|", "\\|") if isinstance(v, str) else v)
        if "method" in table.md:  # a row's label: text from outside (a submission's name)
            shown["method"] = table.md["method"].map(md_label)
        body = shown.to_markdown(index=False, disable_numparse=True)
        evaluations = list(table.csv["evaluation"]) if "evaluation" in table.csv else ()
        text = (f"# {title}\n\n{card(protocol, _points_card(table, protocol), evaluations)}"
                f"\n\n{body}\n\n"
                f"{table.note} All columns: [{csv.name}]({csv.name}).\n")
    else:
        text = f"# {title}\n\n_no method of this table was run_\n"
    atomic_text(md, text)
    return [csv, md]


def write_leaderboards(folder: str | Path, examples: int = 3) -> list[Path]:
    """Write every table, figure and index of the leaderboard folder ``folder`` from its
    scored results (see module doc), holding its lock (:mod:`corri2p.locks`: a concurrent
    submission or run waits); return the files written."""
    if not Path(folder).is_dir():
        raise Corri2pError(f"{folder}: no such leaderboard folder")
    with folder_lock(folder, "writing its tables"):
        return _write_leaderboards(Path(folder), examples)


def _write_leaderboards(out: Path, examples: int) -> list[Path]:
    entries = load_entries(out)
    if not entries:
        raise Corri2pError(f"{out}: no scored results (results.json): run benchmark/run.py, or "
                           "submit predictions with benchmark/evaluate.py --submit")
    run = read_run(out)
    protocol = run.get("protocol") or {}
    if not protocol:
        raise Corri2pError(f"{out}: no run.json with the protocol")
    results, stale = rows_of(entries, run.get("test_set"), run.get("protocol"))
    written: list[Path] = []
    shown = {r.spec.name for r in results}  # (rows of another test set left out)
    scored = [e for e in entries if e.name in shown]
    for table in build_tables(results, protocol, success_spreads(scored)):
        written += write_table(table, out, protocol)
    written += write_claims(out, scored, protocol["dataset"])
    written += write_seeds(out, scored, protocol["dataset"])
    written += write_robustness(out)
    for fig in (fig_registration_recall(results, out / "fig6_registration_recall.png"),
                fig_matching_recall(results, out / "fig7_matching_recall.png"),
                fig_histograms(results, out / "fig8_error_histograms.png")):
        if fig is not None:
            written.append(fig)
    drawn = {"fig6_registration_recall.png", "fig7_matching_recall.png",
             "fig8_error_histograms.png"}
    test_file = Path(run["test_file"]) if run.get("test_file") else None
    if test_file is not None and test_file.is_file():
        from .examples import overlap_examples

        written += overlap_examples(results, test_file, out, examples)
        drawn |= {"fig9_overlap_examples.png", "fig10_correspondences.png"}
    for name in drawn - {p.name for p in written}:  # a figure of an earlier run's rows
        (out / name).unlink(missing_ok=True)
    written.append(_write_index(out, written, protocol, results, run, stale))
    if out.parent.name == "robust" and (out.parent.parent / "results.json").is_file():
        # a derived test set's folder (corri2p.bench.robust): its parent's robustness table
        with folder_lock(out.parent.parent, "writing its robustness table"):
            written += write_robustness(out.parent.parent)
    if out.resolve().parent == leaderboards_dir().resolve():  # a folder of the suite's index
        publish(out.parent)
    else:  # a folder of its own: its own page
        from .page import write_folder_page

        written.append(write_folder_page(out))
    return written


def publish(root: Path) -> list[Path]:
    """The suite-wide views of ``root`` (``leaderboards/``): its README index, the page
    ``index.html`` and the README's generated results block."""
    from .page import write_page
    from .readme import update_readme

    with folder_lock(root, "writing the page"):
        written = [write_root_index(root), write_page(root)]
        readme = root.resolve().parent / "README.md"
        if readme.is_file() and update_readme(readme, root):
            written.append(readme)
    return written


def _write_index(out: Path, written: list[Path], protocol: dict[str, Any],
                 results: Sequence[MethodResult], run: dict[str, Any], stale: list[str]
                 ) -> Path:
    # the figures written now, and the examples (Figs. 9, 10) kept from the run that could
    # draw them (they need the test file, which a re-render elsewhere may lack)
    names = {p.name for p in written} | {f for f in FIGURES if (out / f).is_file()}
    lines = [f"# Leaderboards: {protocol['dataset']} (profile `{protocol['profile']}`)", "",
             f"Protocol: perturbation {protocol['perturbation']}; image {protocol['image']}; "
             f"{protocol['points']} points per cloud. Methods: "
             + ", ".join(f"`{r.spec.name}`" for r in results if r.spec.source == "method")
             + ".", ""]
    submitted = [r for r in results if r.spec.source == "submission"]
    if submitted:
        lines += ["Submitted results (outside predictions files scored on this test set, "
                  "marked `[submitted]` in the tables; [submissions.json](submissions.json)): "
                  + ", ".join(f"{md_label(r.spec.label)} (`{r.spec.name}`)" for r in submitted)
                  + ".", ""]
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
    if "claims.md" in names:
        lines.append("- [The paper's claims, checked](claims.md) ([CSV](claims.csv))")
    if "seeds.md" in names:
        lines.append("- [Training seeds](seeds.md) ([CSV](seeds.csv))")
    if "robustness.md" in names:
        lines.append(f"- [Robustness: derived test sets](robustness.md) ([CSV](robustness.csv),"
                     f" [figure]({ROBUST_FIGURE}); one folder of scored rows per set in "
                     "[robust/](robust/))")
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
    atomic_text(path, "\n".join(lines))
    return path


def write_root_index(root: Path) -> Path:
    """``leaderboards/README.md``: one line per dataset folder and the perf tables."""
    lines = ["# Leaderboards", "",
             "Written by `python benchmark/run.py` (tables and figures of the CorrI2P paper per "
             "dataset) and `python benchmark/perf.py` (speed and size benchmarks). Every table "
             "and figure on one page: [index.html](index.html) (open it in a browser; it needs "
             "no server).", ""]
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        if (d / "README.md").exists() and d.name != "perf":
            lines.append(f"- [{d.name}]({d.name}/README.md)")
    perf = root / "perf"
    if perf.is_dir():
        lines += ["", "## Performance", ""]
        lines += [f"- [{p.stem}](perf/{p.name})" for p in sorted(perf.glob("*.md"))]
    atomic_text(root / "README.md", "\n".join(lines) + "\n")
    return root / "README.md"
