"""The paper's claims, checked: each claim of ``claims.yaml`` (data, not prose) measured on a
leaderboard folder's rows under each protocol, with its interval and verdict, written as
``claims.csv`` and ``claims.md`` (and summarised on the page and in the README block).

A claim compares two rows on the same test pairs (:mod:`corri2p.metrics.paired`: a paired
bootstrap interval of the difference, and an exact McNemar test for 0/1 success flags) or one
row's mean against a value. Its verdict: ``holds`` when the 95 % interval lies on the claimed
side, ``reversed`` when it lies on the other, ``not decided at this size`` when it covers the
boundary, ``rows missing`` (naming them) when the folder lacks a row the claim needs, and
``not measured`` when a row lacks the per-pair column. A missing claim is never dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from ..errors import ConfigError
from ..eval.compare import aligned
from ..eval.results import Entry
from ..metrics.paired import compare_paired, mean_ci, paired_mean_diff_ci
from ..safewrite import atomic_text
from .escape import csv_cells, md_text
from .rows import split_name
from .seeds import seed_rows_of, train_seed

__all__ = ["Claim", "Verdict", "load_claims", "check_claims", "write_claims", "CLAIMS_FILE",
           "VERDICTS", "summary_line"]

CLAIMS_FILE = Path(__file__).with_name("claims.yaml")
VERDICTS = ("holds", "reversed", "not decided at this size", "rows missing", "not measured")
KINDS = ("better", "above")
FLAG_METRICS = ("success_5m_10deg", "success_2m_5deg")


@dataclass(frozen=True)
class Claim:
    """One claim: row ``a`` better than row ``b`` on ``metric`` (``kind: better``; smaller is
    better with ``lower``), or ``a``'s mean ``metric`` above ``value`` (``kind: above``)."""

    id: str
    source: str
    text: str
    a: str
    metric: str
    kind: str = "better"
    b: str = ""
    lower: bool = False
    value: float | None = None


@dataclass
class Verdict:
    """A claim measured on one folder under one protocol (rates and means as measured)."""

    claim: Claim
    protocol: str
    rows: tuple[str, ...]
    verdict: str
    value_a: float = float("nan")
    value_b: float = float("nan")
    diff: float = float("nan")
    ci_low: float = float("nan")
    ci_high: float = float("nan")
    p_mcnemar: float = float("nan")
    n_pairs: int = 0
    missing: list[str] = field(default_factory=list)
    # with rows at other training seeds: the verdict of each seed pairing (a's seed, b's
    # seed) -> verdict; ``verdict`` combines them, the values are the seed-0 rows'
    pairings: dict[tuple[int, int], str] = field(default_factory=dict)


def load_claims(path: str | Path = CLAIMS_FILE) -> list[Claim]:
    """The claims of ``path`` (``claims.yaml``), checked: known keys and kinds, unique ids."""
    path = Path(path)
    doc = yaml.safe_load(path.read_text()) or {}
    out: list[Claim] = []
    known = set(Claim.__dataclass_fields__)
    for i, d in enumerate(doc.get("claims") or []):
        where = f"{path.name}: claim {i + 1} ({d.get('id', '?') if isinstance(d, dict) else d})"
        if not isinstance(d, dict) or not {"id", "source", "text", "a", "metric"} <= set(d):
            raise ConfigError(f"{where}: needs id, source, text, a and metric")
        if set(d) - known:
            raise ConfigError(f"{where}: unknown keys {sorted(set(d) - known)}")
        c = Claim(**d)
        if c.kind not in KINDS:
            raise ConfigError(f"{where}: kind {c.kind!r} is not one of {KINDS}")
        if c.kind == "better" and not c.b:
            raise ConfigError(f"{where}: a 'better' claim needs b")
        if c.kind == "above" and c.value is None:
            raise ConfigError(f"{where}: an 'above' claim needs value")
        out.append(c)
    ids = [c.id for c in out]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{path.name}: duplicate claim ids")
    return out


def _row(name: str, protocol: str) -> str:
    return name if protocol == "corrected" else f"{name}@{protocol}"


def _side(lo: float, hi: float, lower: bool) -> str:
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "not measured"
    if lower:
        lo, hi = -hi, -lo
    if lo > 0:
        return "holds"
    if hi < 0:
        return "reversed"
    return "not decided at this size"


def combine(verdicts: list[str]) -> str:
    """The verdict of a claim over its seed pairings: ``holds`` (or ``reversed``) only when
    every pairing holds (is reversed); ``not measured`` when none was measured; otherwise
    ``not decided at this size``."""
    if not verdicts or all(v == "not measured" for v in verdicts):
        return "not measured"
    for v in ("holds", "reversed"):
        if all(x == v for x in verdicts):
            return v
    return "not decided at this size"


def _measure(c: Claim, protocol: str, by_name: dict[str, Entry],
             entries: list[Entry] | None = None) -> Verdict:
    """Claim ``c`` under ``protocol``: on the rows themselves, and where they have rows at
    other training seeds (:mod:`.seeds`) on every pairing of a seed of ``a`` with one of
    ``b``, combined by :func:`combine` (the values shown are the rows' own)."""
    v = _measure_rows(c, protocol, by_name)
    if v.verdict == "rows missing" or not entries:
        return v
    names = [_row(c.a, protocol)] + ([_row(c.b, protocol)] if c.kind == "better" else [])
    sides = [[(train_seed(by_name[n]), by_name[n])] + [(train_seed(e), e)
                                                       for e in seed_rows_of(entries, n)]
             for n in names]
    if all(len(side) == 1 for side in sides):
        return v
    if len(sides) == 1:
        sides.append([(0, None)])
    own = (sides[0][0][1], sides[1][0][1])  # the rows themselves: measured above
    for sa, ea in sides[0]:
        for sb, eb in sides[1]:
            if ea is own[0] and eb is own[1]:
                v.pairings[(sa, sb)] = v.verdict
                continue
            rows = {names[0]: ea, **({names[1]: eb} if eb is not None else {})}
            v.pairings[(sa, sb)] = _measure_rows(c, protocol, rows).verdict
    v.verdict = combine(list(v.pairings.values()))
    return v


def _measure_rows(c: Claim, protocol: str, by_name: dict[str, Entry]) -> Verdict:
    names = [_row(c.a, protocol)] + ([_row(c.b, protocol)] if c.kind == "better" else [])
    missing = [n for n in names if n not in by_name]
    if missing:
        return Verdict(c, protocol, tuple(names), "rows missing", missing=missing)
    ea = by_name[names[0]]
    if c.kind == "above":
        col = ea.scores.per_pair.get(c.metric)
        if col is None:
            return Verdict(c, protocol, tuple(names), "not measured", missing=[c.metric])
        mean, lo, hi = mean_ci(col)
        v = _side(lo - c.value, hi - c.value, c.lower) if np.isfinite(mean) else "not measured"
        return Verdict(c, protocol, tuple(names), v, mean, float(c.value), mean - c.value,
                       lo, hi, n_pairs=int(np.isfinite(np.asarray(col, float)).sum()))
    eb = by_name[names[1]]
    pair = aligned(ea, eb, c.metric)
    if pair is None:
        return Verdict(c, protocol, tuple(names), "not measured", missing=[c.metric])
    xa, xb = pair
    if c.metric in FLAG_METRICS:
        r = compare_paired(xa.astype(bool), xb.astype(bool))
        return Verdict(c, protocol, tuple(names), _side(r.ci_low, r.ci_high, c.lower),
                       r.rate_a, r.rate_b, r.diff, r.ci_low, r.ci_high, r.p_mcnemar, r.n_pairs)
    diff, lo, hi = paired_mean_diff_ci(xa, xb)
    ok = np.isfinite(xa) & np.isfinite(xb)
    return Verdict(c, protocol, tuple(names), _side(lo, hi, c.lower),
                   float(xa[ok].mean()) if ok.any() else float("nan"),
                   float(xb[ok].mean()) if ok.any() else float("nan"), diff, lo, hi,
                   n_pairs=int(ok.sum()))


def check_claims(entries: list[Entry], claims: list[Claim] | None = None,
                 protocols: tuple[str, ...] | None = None) -> list[Verdict]:
    """Every claim under every protocol of ``entries`` (those their names carry, ``corrected``
    first), in the claims' order."""
    claims = load_claims() if claims is None else claims
    by_name = {e.name: e for e in entries}
    if protocols is None:
        seen = {split_name(e.name)[1] for e in entries if e.source == "method"}
        protocols = tuple(["corrected"] + sorted(seen - {"corrected"}))
    return [_measure(c, p, by_name, entries) for c in claims for p in protocols]


def _fmt(v: Verdict) -> str:
    """What was measured, as text."""
    c = v.claim
    if v.verdict == "rows missing":
        return "rows missing: " + ", ".join(f"`{m}`" for m in v.missing)
    if v.verdict == "not measured" and v.missing:
        return f"no per-pair `{v.missing[0]}`"
    if c.metric in FLAG_METRICS:
        return (f"{v.value_a:.1%} vs {v.value_b:.1%}: {v.diff * 100:+.1f} points "
                f"[{v.ci_low * 100:+.1f}, {v.ci_high * 100:+.1f}], McNemar p = "
                f"{v.p_mcnemar:.2g}")
    scale, unit = (1000.0, " ms") if c.metric.startswith("time_") else (1.0, "")

    def f(x: float) -> str:
        return f"{x * scale:.3g}{unit}"

    if c.kind == "above":
        return f"{f(v.value_a)} (above {c.value:g}?) [{f(v.ci_low)}, {f(v.ci_high)}]"
    return (f"{f(v.value_a)} vs {f(v.value_b)}: {v.diff * scale:+.3g}{unit} "
            f"[{v.ci_low * scale:+.3g}, {v.ci_high * scale:+.3g}]")


def claims_frame(verdicts: list[Verdict]) -> pd.DataFrame:
    """Every column of every verdict (the CSV)."""
    return pd.DataFrame([{
        "id": v.claim.id, "source": v.claim.source, "claim": v.claim.text,
        "protocol": v.protocol, "rows": " vs ".join(v.rows), "metric": v.claim.metric,
        "value_a": v.value_a, "value_b": v.value_b, "diff": v.diff, "ci95_low": v.ci_low,
        "ci95_high": v.ci_high, "p_mcnemar": v.p_mcnemar, "pairs": v.n_pairs,
        "measured": _fmt(v), "seed pairings": _pairings(v), "verdict": v.verdict}
        for v in verdicts])


def _pairings(v: Verdict) -> str:
    """``9 seed pairings: 7 hold, 2 not decided at this size`` (``""`` without seeds)."""
    if not v.pairings:
        return ""
    counts = {k: sum(x == k for x in v.pairings.values()) for k in VERDICTS}
    words = {"holds": "hold"}
    n = len(v.pairings)
    return (f"{n} seed pairing{'s' if n > 1 else ''}: "
            + ", ".join(f"{k_n} {words.get(k, k)}" for k, k_n in counts.items() if k_n))


def summary_line(verdicts: list[Verdict]) -> str:
    """``12 claims x 2 protocols: 5 hold, 2 reversed, ...`` (the verdicts counted)."""
    counts = {k: sum(v.verdict == k for v in verdicts) for k in VERDICTS}
    words = {"holds": "hold", "reversed": "reversed", "not decided at this size":
             "not decided at this size", "rows missing": "with rows missing",
             "not measured": "not measured"}
    return ", ".join(f"{n} {words[k]}" for k, n in counts.items() if n)


def write_claims(folder: Path, entries: list[Entry], dataset: str) -> list[Path]:
    """``claims.csv`` and ``claims.md`` of ``folder`` from its scored rows."""
    verdicts = check_claims(entries)
    df = claims_frame(verdicts)
    csv, md = folder / "claims.csv", folder / "claims.md"
    atomic_text(csv, csv_cells(df).to_csv(index=False, float_format="%.6g"))
    shown = pd.DataFrame({"source": df["source"], "claim": df["claim"].map(md_text),
                          "protocol": df["protocol"], "measured (95 % interval)":
                          df["measured"], "verdict": df["verdict"]})
    seeded = bool(len(df)) and bool((df["seed pairings"] != "").any())
    if seeded:
        shown.insert(4, "over training seeds", df["seed pairings"])
    body = shown.to_markdown(index=False, disable_numparse=True) if len(shown) else ""
    text = (f"# The paper's claims, checked: {dataset}\n\n"
            "Each claim the CorrI2P paper makes from its tables, measured on this folder's rows "
            "on the same test pairs, per protocol: the difference (row a minus row b) with a "
            "paired bootstrap 95 % interval over the test pairs (an exact McNemar test for the "
            "success flags), or a mean against a value. **holds**: the interval lies on the "
            "claimed side; **reversed**: on the other; **not decided at this size**: it covers "
            "the boundary (more test pairs or training would be needed); **rows missing**: "
            "this folder lacks a row the claim needs. "
            + ("Where a row has rows at other training seeds ([seeds.md](seeds.md)), the claim "
               "is measured for every pairing of a seed of row a with a seed of row b (the "
               "measured values are the rows' own, seed 0) and **holds** (or is "
               "**reversed**) only when every pairing does; otherwise it is not decided. "
               if seeded else "")
            + "Claims are data: "
            "`corri2p/report/claims.yaml`. All columns: [claims.csv](claims.csv).\n\n"
            f"{len(verdicts)} checks: {summary_line(verdicts)}.\n\n{body}\n")
    atomic_text(md, text)
    return [csv, md]
