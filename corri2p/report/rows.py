"""What a table row is made of: a scored entry of the leaderboard folder with its label, row
keys and the paper's numbers (``zoo.yaml`` for the zoo's methods), in the zoo's order."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..eval.results import Entry
from ..eval.score import Scores

__all__ = ["RowSource", "MethodResult", "zoo_display", "rows_of"]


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


def rows_of(entries: list[Entry], test_set: str | None, protocol: dict[str, Any] | None = None
            ) -> tuple[list[MethodResult], list[str]]:
    """The rows of ``entries`` in the zoo's order (then the others in theirs), and a note for
    each submission left out because it was made on another test set."""
    zoo = zoo_display()
    order = {name: i for i, name in enumerate(zoo)}
    entries = sorted(entries, key=lambda e: (e.source == "submission",
                                             order.get(e.name, len(order))))
    out, stale = [], []
    for e in entries:
        made_on = e.info.get("protocol") or {}
        if (test_set and e.test_set != test_set) or any(
                protocol and made_on.get(k) not in (None, protocol.get(k))
                for k in ("points", "image")):
            stale.append(e.name)  # another test set, or the same pairs at another profile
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

