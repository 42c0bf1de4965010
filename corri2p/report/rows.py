"""What a table row is made of: a scored entry of the leaderboard folder with its label, row
keys and the paper's numbers (``paper.yaml`` for the shipped methods), in the paper's order."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..eval.results import Entry
from ..eval.score import Scores
from .escape import SUBMITTED, legend_text

__all__ = ["RowSource", "MethodResult", "PROTOCOL_ORDER", "split_name", "legend_label",
           "method_display", "network_text", "rows_of"]


@dataclass(frozen=True)
class RowSource:
    """What the tables know of a row: its name, label, groups, row keys (``table``) and the
    paper's numbers (``paper``), the last two from paper.yaml."""

    name: str
    label: str
    groups: tuple[str, ...]
    table: dict[str, Any] = field(default_factory=dict)
    paper: dict[str, Any] = field(default_factory=dict)
    source: str = "method"
    protocol: str = "corrected"  # the evaluation protocol the row ran under
    network: str = ""  # where its networks came from and how long they trained ("zoo, 4000 steps")


@dataclass
class MethodResult:
    spec: RowSource
    scores: Scores
    attrs: dict[str, Any] = field(default_factory=dict)  # predictions-file attributes
    predictions: Path | None = None


def legend_label(r: MethodResult) -> str:
    """A row's label in a figure legend: ``CorrI2P (official)`` under a protocol other than
    ``corrected``."""
    proto = r.spec.protocol
    label = legend_text(r.spec.label)
    return label if proto == "corrected" else f"{label} ({proto})"


def method_display() -> dict[str, dict[str, Any]]:
    """``corri2p/report/paper.yaml``: per shipped method, in the paper's order, its ``label``,
    ``rows`` (its row keys in the paper's tables) and ``paper`` (the paper's numbers)."""
    import yaml

    path = Path(__file__).with_name("paper.yaml")
    return yaml.safe_load(path.read_text()) or {}


PROTOCOL_ORDER = ("corrected", "official")


def split_name(name: str) -> tuple[str, str]:
    """A row's method config and protocol: ``"corri2p@official"`` -> ``("corri2p",
    "official")``, a plain name -> ``(name, "corrected")``."""
    base, _, proto = name.partition("@")
    return base, proto or "corrected"


def network_text(info: dict[str, Any]) -> str:
    """Where a row's networks came from and how many steps each trained: ``zoo, 4000 steps``,
    ``trained here, 250 steps`` (roles joined by ``; `` when they differ; ``""`` when the
    entry does not say, e.g. a submission)."""
    sources, steps = info.get("network_source") or {}, info.get("train_steps") or {}
    parts = []
    for role in sources:
        n = steps.get(role)
        text = sources[role] + (f", {n} steps" if n is not None else "")
        if len(sources) > 1 and role != "network":
            text = f"{role}: {text}"
        parts.append(text)
    return "; ".join(dict.fromkeys(parts))


def rows_of(entries: list[Entry], test_set: str | None, protocol: dict[str, Any] | None = None
            ) -> tuple[list[MethodResult], list[str]]:
    """The rows of ``entries`` in the paper's order (then the others in theirs), each method's
    protocols in :data:`PROTOCOL_ORDER`, and a note for each submission left out because it was
    made on another test set. The paper's numbers go with a method's ``official`` row (the
    tables show them beside a corrected row only when that method has no official row there)."""
    shipped = method_display()
    order = {name: i for i, name in enumerate(shipped)}

    def rank(e: Entry) -> tuple:
        base, proto = split_name(e.name)
        p = PROTOCOL_ORDER.index(proto) if proto in PROTOCOL_ORDER else len(PROTOCOL_ORDER)
        return (e.source == "submission", order.get(base, len(order)), p)

    entries = sorted(entries, key=rank)
    out, stale = [], []
    for e in entries:
        made_on = e.info.get("protocol") or {}
        if (test_set and e.test_set != test_set) or any(
                protocol and made_on.get(k) not in (None, protocol.get(k))
                for k in ("points", "image")):
            stale.append(e.name)  # another test set, or the same pairs at another profile
            continue
        base, proto = split_name(e.name) if e.source == "method" else (e.name, "corrected")
        proto = str(e.info.get("evaluation", proto))
        d = shipped.get(base, {}) if e.source == "method" else {}
        label = d.get("label", e.label)
        table = d.get("rows", {})
        if e.source == "submission":
            label = f"{e.label}{SUBMITTED}"
            table = {"table5": {"pc": label, "img": label}}
        elif not d:
            table = {"table5": {"pc": label, "img": label}}
        spec = RowSource(e.name, label, tuple(e.groups), table, d.get("paper", {}), e.source,
                         proto, network_text(e.info))
        pred = Path(e.predictions) if e.predictions else None
        out.append(MethodResult(spec, e.scores, e.attrs, pred))
    return out, stale

