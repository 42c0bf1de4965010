"""Two rows of a leaderboard folder compared on their common test pairs
(:mod:`corri2p.metrics.paired`): ``benchmark/evaluate.py --compare A B``.

A row is any entry of the folder's ``results.json``: a method the harness ran (``corri2p``,
``grid_cls_epnp@official``) or a submission, by its name (or its label). Both must be scored on
the same test set; their per-pair flags are aligned by pair id.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import Corri2pError
from ..metrics.paired import PairedComparison, compare_paired
from .results import Entry, load_entries

__all__ = ["FLAGS", "find_row", "aligned", "aligned_rows", "compare_rows", "format_comparison"]

# the per-pair success flags compared, with their names in the tables
FLAGS = {"success_5m_10deg": "succ. rate (5 m, 10°)", "success_2m_5deg": "acc. (2 m, 5°)"}


def find_row(entries: list[Entry], name: str, folder: Path) -> Entry:
    """The entry called ``name`` (its name, else its label), or an error naming the rows."""
    for e in entries:
        if e.name == name:
            return e
    by_label = [e for e in entries if e.label == name]
    if len(by_label) == 1:
        return by_label[0]
    from ..errors import did_you_mean

    names = [e.name for e in entries]
    raise Corri2pError(f"{folder}: no row {name!r}{did_you_mean(name, names)}; its rows: "
                       f"{', '.join(names) or 'none'}")


def aligned(ea: Entry, eb: Entry, column: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The per-pair ``column`` of two rows on their common test pairs (in ``ea``'s order), as
    float arrays; None when either row lacks the column."""
    x = aligned_rows([ea, eb], column)
    return None if x is None else (x[0], x[1])


def aligned_rows(rows: list[Entry], column: str) -> np.ndarray | None:
    """``(len(rows), N)``: the per-pair ``column`` of each row on the ``N`` test pairs all of
    them have (in the first row's order), as floats; None when a row lacks the column."""
    frames = [e.scores.per_pair for e in rows]
    if any(column not in f for f in frames):
        return None
    common = pd.Index(frames[0]["pair_id"])
    for f in frames[1:]:
        common = common.intersection(pd.Index(f["pair_id"]), sort=False)
    return np.stack([f.set_index("pair_id").loc[common, column].to_numpy(dtype=np.float64)
                     for f in frames])


def compare_rows(folder: str | Path, a: str, b: str, n_boot: int = 10000, seed: int = 0
                 ) -> dict[str, PairedComparison]:
    """Row ``a`` against row ``b`` of ``folder``: per flag of :data:`FLAGS`, the paired
    difference, its bootstrap interval and the exact McNemar p-value."""
    folder = Path(folder)
    entries = load_entries(folder)
    ea, eb = find_row(entries, a, folder), find_row(entries, b, folder)
    if ea.test_set != eb.test_set:
        raise Corri2pError(f"{folder}: {ea.name} and {eb.name} were scored on different test "
                           "sets; a paired comparison needs the same pairs")
    out = {}
    for flag in FLAGS:
        xa, xb = aligned(ea, eb, flag)
        if not xa.size:
            raise Corri2pError(f"{folder}: {ea.name} and {eb.name} share no test pair")
        out[flag] = compare_paired(xa.astype(bool), xb.astype(bool), n_boot=n_boot, seed=seed)
    return out


def format_comparison(a: str, b: str, result: dict[str, PairedComparison]) -> str:
    """The comparison as a few lines of text."""
    n = next(iter(result.values())).n_pairs
    lines = [f"{a} vs {b} on {n} common test pairs (paired bootstrap 95 % interval of the "
             "difference; exact McNemar test on the pairs where they disagree):"]
    for flag, c in result.items():
        verdict = {"a better": f"{a} better", "b better": f"{b} better"}.get(c.verdict,
                                                                           c.verdict)
        lines.append(f"  {FLAGS[flag]}: {c.rate_a:.1%} vs {c.rate_b:.1%}, difference "
                     f"{c.diff * 100:+.1f} points [{c.ci_low * 100:+.1f}, "
                     f"{c.ci_high * 100:+.1f}]; only {a}: {c.a_only}, only {b}: {c.b_only}, "
                     f"McNemar p = {c.p_mcnemar:.3g}; {verdict}")
    return "\n".join(lines)
