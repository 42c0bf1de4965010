"""The leaderboard page, ``leaderboards/index.html``: every leaderboard folder's protocol card,
tables (sortable by any column) and figures, with submitted results marked.

One HTML file with its style and script inline: no server, nothing fetched from the network, no
framework. The figures are the PNGs beside it, referenced by relative path (embedding them
would make the page several MB). A folder without scored results (``results.json``: made by an
older version of the suite) shows its Markdown tables' CSVs as they are.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import pandas as pd

from .. import jsonio
from ..errors import Corri2pError
from ..eval.results import load_entries, read_run
from ..logs import get_logger
from ..safewrite import atomic_text
from .figures import FIGURES
from .robustness import FIGURE as ROBUST_FIGURE
from .robustness import family_summary, summary_text
from .rows import rows_of
from .seeds import success_spreads
from .tables import TABLES, build_tables, card

__all__ = ["write_page", "write_folder_page", "PAGE"]

PAGE = "index.html"

log = get_logger(__name__)

_STYLE = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 0 auto; max-width: 1280px;
       padding: 0 24px 48px; color: #1b1f24; }
h1 { margin: 24px 0 4px; } h2 { margin-top: 40px; border-bottom: 2px solid #d0d7de; }
h3 { margin: 28px 0 6px; }
nav a { margin-right: 14px; }
.card { background: #f6f8fa; border: 1px solid #d0d7de; border-radius: 6px;
        padding: 8px 12px; }
.note { color: #57606a; font-size: 12.5px; max-width: 1000px; }
table.lb { border-collapse: collapse; margin: 6px 0; }
table.lb th, table.lb td { border: 1px solid #d0d7de; padding: 3px 8px; white-space: nowrap; }
table.lb th { background: #eaeef2; cursor: pointer; user-select: none;
              white-space: normal; min-width: 56px; }
table.lb th[aria-sort=ascending]::after { content: " \\25B2"; }
table.lb th[aria-sort=descending]::after { content: " \\25BC"; }
table.lb td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.submitted td { background: #fff8c5; }
figure { margin: 12px 0; } figure img { max-width: 100%; border: 1px solid #d0d7de; }
figcaption { color: #57606a; font-size: 12.5px; }
"""

# sort by the first number of a cell ("33.1 %", "2.53 ± 0.41", "12 / 160"), "> 1000" above
# every number, empty and "n/a" last; text cells alphabetically
_SCRIPT = """
function cellKey(text) {
  const t = text.trim();
  if (t === '' || t === 'n/a') return null;
  if (t.startsWith('>')) return Infinity;
  const m = t.match(/^-?\\d+(\\.\\d+)?/);
  return m ? parseFloat(m[0]) : t.toLowerCase();
}
function sortTable(th) {
  const table = th.closest('table');
  const col = Array.from(th.parentNode.children).indexOf(th);
  const asc = th.getAttribute('aria-sort') !== 'ascending';
  table.querySelectorAll('th').forEach(h => h.removeAttribute('aria-sort'));
  th.setAttribute('aria-sort', asc ? 'ascending' : 'descending');
  const body = table.tBodies[0];
  const rows = Array.from(body.rows);
  rows.sort((a, b) => {
    const x = cellKey(a.cells[col].textContent), y = cellKey(b.cells[col].textContent);
    if (x === null && y === null) return 0;
    if (x === null) return 1;
    if (y === null) return -1;
    const c = (typeof x === typeof y) ? (x < y ? -1 : x > y ? 1 : 0)
                                      : (typeof x === 'number' ? -1 : 1);
    return asc ? c : -c;
  });
  rows.forEach(r => body.appendChild(r));
}
document.querySelectorAll('table.lb th').forEach(th =>
  th.addEventListener('click', () => sortTable(th)));
"""


def _e(x: Any) -> str:
    return html.escape(str(x))


def _table_html(df: pd.DataFrame, table_id: str, submitted: list[bool] | None = None) -> str:
    head = "".join(f"<th>{_e(c)}</th>" for c in df.columns)
    rows = []
    for i, (_, row) in enumerate(df.iterrows()):
        cls = ' class="submitted"' if submitted and submitted[i] else ""
        cells = []
        for v in row:
            text = "" if v is None or (isinstance(v, float) and pd.isna(v)) else str(v)
            num = text[:1].isdigit() or text[:2] in ("> ", "n/") or text[:1] == "-"
            cells.append(f'<td{" class=num" if num else ""}>{_e(text)}</td>')
        rows.append(f"<tr{cls}>{''.join(cells)}</tr>")
    return (f'<table class="lb" id="{_e(table_id)}"><thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(rows)}</tbody></table>")


def _inline_md(text: str) -> str:
    """The bits of Markdown the notes use: `code` and **bold**, escaped."""
    import re

    out = _e(text)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", out)


def _folder_section(folder: Path, root: Path) -> str:
    """One folder's section of the page ``root/index.html`` (``root`` the folder itself for
    its own page: links relative to it)."""
    name = folder.name
    href = "" if folder.resolve() == root.resolve() else f"{_e(name)}/"
    parts = [f'<h2 id="{_e(name)}">{_e(name)}</h2>']
    run = read_run(folder)
    entries = load_entries(folder)
    if not entries or not run.get("protocol"):
        parts.append('<p class="card">Made by an older version of the suite (no '
                     f'<code>results.json</code>): its tables as written, from '
                     f'<a href="{href}README.md">{href}README.md</a>.</p>')
        for tname, title in TABLES.items():
            csv = folder / f"{tname}.csv"
            if csv.is_file() and csv.stat().st_size > 1:  # an empty table is an empty file
                df = pd.read_csv(csv)
                parts += [f"<h3>{_e(title)}</h3>", _table_html(df, f"{name}-{tname}")]
    else:
        protocol = run["protocol"]
        results, stale = rows_of(entries, run.get("test_set"), run.get("protocol"))
        methods = [r for r in results if r.spec.source == "method"]
        submitted = [r for r in results if r.spec.source == "submission"]
        skipped = (run.get("skipped_frames") or {}).get("frames", [])
        info = [_inline_md(card(protocol, evaluations=[r.spec.protocol for r in results])),
                f"Methods run: {len(methods)}; test pairs: "
                f"{results[0].scores.summary['n_pairs'] if results else 0}; skipped frames: "
                f"{len(skipped)}."]
        if submitted:
            info.append("Submitted (outside predictions, highlighted): "
                        + ", ".join(_e(r.spec.label) for r in submitted) + ".")
        if stale:
            info.append("Left out (made on another test set): " + ", ".join(map(_e, stale)))
        over = {**{f"net.{k}": v for k, v in (run.get("net_overrides") or {}).items()},
                **{f"method.{k}": v for k, v in (run.get("method_overrides") or {}).items()}}
        if over:
            info.append("Overrides of the profile: " + "; ".join(
                f"<code>{_e(k)}</code> {_e(jsonio.dumps(v))}" for k, v in sorted(over.items())))
        parts.append('<div class="card">' + "<br>".join(info) + "</div>")
        shown = {r.spec.name for r in results}
        seeds = success_spreads([e for e in entries if e.name in shown])
        for table in build_tables(results, protocol, seeds):
            if not len(table.md):
                continue
            marks = list(table.csv["source"] == "submission") if "source" in table.csv else None
            parts += [f"<h3>{_e(TABLES[table.name])}</h3>",
                      _table_html(table.md, f"{name}-{table.name}", marks),
                      f'<p class="note">{_inline_md(table.note)} All columns: '
                      f'<a href="{href}{table.name}.csv">{table.name}.csv</a>.</p>']
    claims = folder / "claims.csv"
    if claims.is_file() and claims.stat().st_size > 1:
        df = pd.read_csv(claims, keep_default_na=False)
        cols = ["source", "claim", "protocol", "measured", "seed pairings", "verdict"]
        df = df[[c for c in cols if c in df and (c != "seed pairings" or (df[c] != "").any())]]
        parts += ["<h3>The paper's claims, checked</h3>", _table_html(df, f"{name}-claims"),
                  f'<p class="note">Per protocol, the measured difference with its paired '
                  f'bootstrap 95 % interval and the verdict; <a href="{href}claims.md">'
                  f'claims.md</a>, <a href="{href}claims.csv">claims.csv</a>.</p>']
    if (folder / "seeds.md").is_file():
        parts.append(f'<p class="note">Rows at several training seeds: <a href="{href}'
                     f'seeds.md">seeds.md</a>, <a href="{href}seeds.csv">seeds.csv</a>.</p>')
    robust = folder / "robustness.csv"
    if robust.is_file() and robust.stat().st_size > 1:
        shown = summary_text(family_summary(pd.read_csv(robust)))
        parts += ["<h3>Robustness: derived test sets</h3>",
                  _table_html(shown, f"{name}-robustness"),
                  f'<p class="note">mRR: success on a corrupted set / success on the clean '
                  f'one, averaged over a family; every set and interval: <a href="{href}'
                  f'robustness.md">robustness.md</a>, <a href="{href}robustness.csv">'
                  f'robustness.csv</a>.</p>']
        if (folder / ROBUST_FIGURE).is_file():
            src = (folder / ROBUST_FIGURE).relative_to(root).as_posix()
            parts.append(f'<figure><img src="{_e(src)}" alt="robustness"><figcaption>'
                         "Success against severity, per corruption</figcaption></figure>")
    for fig, title in FIGURES.items():
        if (folder / fig).is_file():
            src = (folder / fig).relative_to(root).as_posix()
            parts.append(f'<figure><img src="{_e(src)}" alt="{_e(title)}">'
                         f"<figcaption>{_e(title)}</figcaption></figure>")
    return "\n".join(parts)


# what a folder that does not read back can raise (edited by hand, written by a newer suite)
UNREADABLE = (Corri2pError, ValueError, KeyError, TypeError, OSError)


def _readable_section(folder: Path, root: Path) -> str:
    """:func:`_folder_section`, or a line saying why the folder cannot be shown: one folder
    that does not read back never breaks the page of the others."""
    try:
        return _folder_section(folder, root)
    except UNREADABLE as e:
        log.warning("%s: left out of %s: its results do not read back (%s)", folder,
                    root / PAGE, e)
        return (f'<h2 id="{_e(folder.name)}">{_e(folder.name)}</h2>'
                f'<p class="card">Its results could not be read: {_e(e)}</p>')


def write_page(root: str | Path) -> Path:
    """Write ``root/index.html`` for every leaderboard folder under ``root`` (a folder with a
    README.md; ``perf`` is left out)."""
    root = Path(root)
    folders = [d for d in sorted(root.iterdir())
               if d.is_dir() and d.name != "perf" and (d / "README.md").is_file()]
    return _write(root, folders)


def write_folder_page(folder: str | Path) -> Path:
    """Write ``folder/index.html``, the page of one leaderboard folder alone (a folder outside
    the suite's ``leaderboards/``, whose page :func:`write_page` writes)."""
    folder = Path(folder)
    return _write(folder, [folder])


def _write(root: Path, folders: list[Path]) -> Path:
    nav = " ".join(f'<a href="#{_e(d.name)}">{_e(d.name)}</a>' for d in folders)
    body = "\n".join(_readable_section(d, root) for d in folders)
    text = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>corri2p leaderboards</title>
<style>{_STYLE}</style></head>
<body>
<h1>corri2p leaderboards</h1>
<p class="note">The CorrI2P paper's tables and figures on every leaderboard of this suite,
written by <code>benchmark/run.py</code> from the scored results; click a column header to sort.
Highlighted rows are outside results submitted with
<code>benchmark/evaluate.py --submit</code>.</p>
<nav>{nav}</nav>
{body}
<script>{_SCRIPT}</script>
</body></html>
"""
    path = root / PAGE
    atomic_text(path, text)
    return path
