"""Rows of one method at several training seeds (a method config's ``seed_of``): their spread
over seeds and pooled interval (:mod:`corri2p.metrics.seeds`), as ``seeds.csv`` / ``seeds.md``
of a leaderboard folder and as columns of Table I.

A seed group is a row (``corri2p``, seed 0 by default) and every row whose entry says
``seed_of`` it under the same protocol (``corri2p_seed1``, ``corri2p_seed2``), each scored on
the same test pairs; the pairs common to all of them are used.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..eval.compare import aligned_rows
from ..eval.results import Entry
from ..metrics.seeds import SeedSpread, seed_spread
from ..safewrite import atomic_text
from .escape import csv_cells, md_label
from .rows import method_display, split_name

__all__ = ["SeedGroup", "seed_groups", "success_spreads", "seed_rows_of", "train_seed",
           "spreads", "seeds_frame", "write_seeds", "SEED_METRICS", "spread_text"]

SEED_METRICS = {"success_5m_10deg": "succ. (5 m, 10°)", "success_2m_5deg": "acc. (2 m, 5°)"}


@dataclass
class SeedGroup:
    """A row and its rows at other training seeds, by seed."""

    name: str  # the row of the method itself (``corri2p``, ``corri2p@official``)
    label: str
    rows: list[tuple[int, Entry]]  # (training seed, row), by seed

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(s for s, _ in self.rows)


def train_seed(e: Entry) -> int:
    """The training seed of a row's network (0 where the entry does not say)."""
    return int((e.info.get("train_seed") or {}).get("network", 0))


def _base_row(e: Entry) -> str:
    """The row ``e`` is a seed of (``""`` for none): its ``seed_of`` under its protocol."""
    base = str(e.info.get("seed_of") or "") if e.source == "method" else ""
    proto = split_name(e.name)[1]
    return "" if not base else (base if proto == "corrected" else f"{base}@{proto}")


def seed_rows_of(entries: list[Entry], name: str) -> list[Entry]:
    """The rows that are ``name`` at another training seed."""
    return [e for e in entries if _base_row(e) == name]


def seed_groups(entries: list[Entry]) -> list[SeedGroup]:
    """Every row that has rows at other seeds, with them (in the rows' order); a group whose
    own row is missing keeps the seed rows there are."""
    by_name = {e.name: e for e in entries}
    shipped = method_display()
    out: dict[str, SeedGroup] = {}
    for e in entries:
        base = _base_row(e)
        if not base:
            continue
        if base not in out:
            own = by_name.get(base)
            label = shipped.get(split_name(base)[0], {}).get("label") or (
                own.label if own else base)
            out[base] = SeedGroup(base, label, [(train_seed(own), own)] if own else [])
        out[base].rows.append((train_seed(e), e))
    for g in out.values():
        g.rows.sort(key=lambda t: t[0])
    return list(out.values())


def success_spreads(entries: list[Entry]) -> dict[str, SeedSpread]:
    """The success rate's spread over seeds of every row that has one, by row name (Table
    I's columns)."""
    return {g.name: sp["success_5m_10deg"] for g in seed_groups(entries)
            if "success_5m_10deg" in (sp := spreads(g))}


def spreads(group: SeedGroup) -> dict[str, SeedSpread]:
    """Per metric of :data:`SEED_METRICS` the group's :class:`SeedSpread`."""
    out = {}
    for col in SEED_METRICS:
        x = aligned_rows([e for _, e in group.rows], col)
        if x is not None:
            out[col] = seed_spread(x, group.seeds)
    return out


def spread_text(s: SeedSpread) -> str:
    """``3 seeds: 65.0 ± 3.2 % (61.9 to 68.1), pooled [59.6, 70.2]``."""
    sd = "" if not np.isfinite(s.sd) else f" ± {100 * s.sd:.1f}"
    return (f"{len(s.seeds)} seeds: {100 * s.mean:.1f}{sd} % ({100 * s.low:.1f} to "
            f"{100 * s.high:.1f}), pooled [{100 * s.pooled_ci_low:.1f}, "
            f"{100 * s.pooled_ci_high:.1f}]")


def seeds_frame(groups: list[SeedGroup]) -> pd.DataFrame:
    """Every column of every group (the CSV): per metric the rate per seed, mean, sd, range
    and the pooled interval."""
    rows = []
    for g in groups:
        row: dict = {"method": g.label, "method id": g.name, "protocol": split_name(g.name)[1],
                     "seeds": " ".join(str(s) for s in g.seeds),
                     "rows": " ".join(e.name for _, e in g.rows)}
        for col, s in spreads(g).items():
            row.update({f"{col} seed {k}": r for k, r in zip(s.seeds, s.rates)})
            row.update({f"{col} mean": s.mean, f"{col} sd": s.sd, f"{col} min": s.low,
                        f"{col} max": s.high, f"{col} pooled 95% CI low": s.pooled_ci_low,
                        f"{col} pooled 95% CI high": s.pooled_ci_high, "pairs": s.n_pairs})
        rows.append(row)
    return pd.DataFrame(rows)


def write_seeds(folder: Path, entries: list[Entry], dataset: str) -> list[Path]:
    """``seeds.csv`` and ``seeds.md`` of ``folder`` (removed where it has no seed group)."""
    csv, md = folder / "seeds.csv", folder / "seeds.md"
    groups = seed_groups(entries)
    if not groups:
        csv.unlink(missing_ok=True)
        md.unlink(missing_ok=True)
        return []
    atomic_text(csv, csv_cells(seeds_frame(groups)).to_csv(index=False, float_format="%.6g"))
    shown = []
    for g in groups:
        sp = spreads(g)
        line = {"method": md_label(g.label), "protocol": split_name(g.name)[1],
                "seeds": ", ".join(str(s) for s in g.seeds)}
        for col, title in SEED_METRICS.items():
            s = sp.get(col)
            line[f"{title} per seed"] = ("n/a" if s is None else
                                         " / ".join(f"{100 * r:.1f}" for r in s.rates) + " %")
            line[f"{title} over seeds"] = "n/a" if s is None else spread_text(s)
        shown.append(line)
    body = pd.DataFrame(shown).to_markdown(index=False, disable_numparse=True)
    text = (f"# Training seeds: {dataset}\n\n"
            "Methods whose networks were trained at several seeds (the same config and budget, "
            "only `train.seed` differs; method configs with `seed_of`), each seed's network "
            "scored on the same test pairs. Per seed the rate; over seeds the mean ± sample "
            "standard deviation and the range (how much one training run moves the number), "
            "and the pooled rate's bootstrap 95 % interval over the test pairs (each pair with "
            "its flags of every seed; docs/METHODS.md \"Training seeds\"). Table I's rows show "
            "the same for their success rate; a claim between two such methods holds only "
            f"when it holds for every seed pairing ([claims.md](claims.md)). All columns: "
            f"[seeds.csv](seeds.csv).\n\n{body}\n")
    atomic_text(md, text)
    return [csv, md]
