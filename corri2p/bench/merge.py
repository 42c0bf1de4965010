"""What a benchmark run keeps, removes and merges of the leaderboard folder it writes into
(``results.json``, ``run.json``): the other methods' rows, their timings, the run records.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from .. import jsonio
from ..errors import Corri2pError
from ..eval.results import Entry
from ..logs import get_logger

__all__ = ["other_rows", "merge_runs", "kept_timings", "first_pair_ids", "log_run"]

log = get_logger(__name__)


def other_rows(lb: Path, names: set[str], test_set: str, conf: DictConfig
               ) -> tuple[list[str], list[str]]:
    """The rows of the leaderboard folder ``lb`` that a run of the methods ``names`` does not
    give: those it keeps, and those it removes; checked before any network trains or method
    predicts. Method rows of another test set, and any row (submissions too) of another
    ``max_test_pairs`` or profile, cannot share the tables with this run's rows, so such a run
    is refused unless ``replace`` (which removes every other method row and the submissions
    that cannot stay, saying so). Submissions of another test set stay: the tables leave them
    out, saying so."""
    from ..eval.results import load_entries, read_run

    if not (lb / "results.json").is_file():
        return [], []
    others = [e for e in load_entries(lb) if e.name not in names]
    if not others:
        return [], []
    run = read_run(lb)
    why = ""
    before = int(run.get("max_test_pairs") or 0)
    if any(e.test_set != test_set for e in others if e.source == "method"):
        why = "another test set"
    elif before != int(conf.max_test_pairs):
        why = f"max_test_pairs={before}"
    elif run.get("profile", conf.profile) != conf.profile:
        why = f"profile {run.get('profile')}"
    if conf.replace:
        drop = [e.name for e in others if e.source == "method"
                or (why and why != "another test set")]
        if drop:
            log.info("%s: replace=true: removing %d rows this run does not give (%s)", lb,
                     len(drop), ", ".join(drop))
        return [e.name for e in others if e.name not in drop], drop
    if why:
        shown = [e.name for e in others]
        raise Corri2pError(
            f"{lb}: holds {len(others)} other rows scored on {why} "
            f"({', '.join(shown[:4])}{', ...' if len(shown) > 4 else ''}); "
            "this run's rows cannot share their tables: write elsewhere (--leaderboards DIR), "
            "or pass replace=true to remove them")
    return [e.name for e in others], []


def merge_runs(prev: dict[str, Any], run: dict[str, Any], kept: list[Entry]) -> dict[str, Any]:
    """``run.json`` of a folder whose rows are this ``run``'s and the ``kept`` entries of
    earlier runs (``prev`` their run): the methods in ``prev``'s order then this run's new
    ones, and of the networks and overrides those of ``prev`` that a kept method row used,
    with this run's over them."""
    if not kept or not prev:
        return run
    names = {e.name for e in kept if e.source == "method"}
    nets = {d for e in kept if e.source == "method" for d in e.info.get("networks", {}).values()}
    configs = {n.partition("@")[0] for n in names}
    out = dict(run)
    before = [m for m in prev.get("methods", []) if m in names or m in run["methods"]]
    out["methods"] = before + [m for m in run["methods"] if m not in before]
    out["network_train_seconds"] = {
        **{d: v for d, v in (prev.get("network_train_seconds") or {}).items() if d in nets},
        **run["network_train_seconds"]}
    out["networks_from_zoo"] = sorted(
        {*(d for d in prev.get("networks_from_zoo") or [] if Path(d).name in nets),
         *run["networks_from_zoo"]})
    net_names = {d.rsplit("-", 1)[0] for d in nets}
    out["net_overrides"] = {**{k: v for k, v in (prev.get("net_overrides") or {}).items()
                               if k in net_names and k not in run["net_overrides"]},
                            **run["net_overrides"]}
    out["method_overrides"] = {
        **{k: v for k, v in (prev.get("method_overrides") or {}).items()
           if (k in names or k in configs) and k.partition("@")[0] not in
           {m.partition("@")[0] for m in run["methods"]}},
        **run["method_overrides"]}
    return out


def kept_timings(entries: list[Entry], old: list[Entry], timings: str) -> list[Entry]:
    """``entries`` with the recorded timings of those whose results did not change
    (``timings=keep``; :func:`corri2p.eval.results.keep_timings`)."""
    from ..eval.results import keep_timings

    if timings == "update":
        return entries
    before = {e.name: e for e in old if e.source == "method"}
    out, kept = [], 0
    for e in entries:
        k = keep_timings(e, before[e.name]) if e.name in before else None
        kept += k is not None
        out.append(k or e)
    if kept:
        log.info("timings: %d of %d rows have the results already recorded; their recorded "
                 "timings are kept (timings=update records this run's, which are in each "
                 "method's summary.json under outputs/)", kept, len(entries))
    return out


def first_pair_ids(test_file: Path, n: int) -> list[str]:
    """The ids of the first ``n`` test pairs ([] for ``n`` 0: every pair)."""
    if not n:
        return []
    from ..data.pairs import PairFile

    with PairFile(test_file) as f:
        return list(f.pair_ids[:n])


def log_run(out_root: Path, record: dict[str, Any]) -> None:
    """Append a run's record (date, seconds) to ``<outputs>/<dataset>/<profile>/runs.jsonl``."""
    import datetime as dt

    out_root.mkdir(parents=True, exist_ok=True)
    record = {"date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"), **record}
    with open(out_root / "runs.jsonl", "a") as f:
        f.write(jsonio.dumps(record) + "\n")
