"""The scored results of a leaderboard folder: what the reporting layer reads.

A leaderboard folder (``leaderboards/<dataset>/``) holds:

- ``results.json``: one entry per row source, by name: ``label``, ``source`` (``method``: a
  method the harness ran; ``submission``: an outside predictions file), ``groups`` (which
  tables and figures it joins), ``test_set`` (``test_set_fingerprint`` of the test file),
  ``summary`` and ``curves`` (pass two), ``attrs`` (the predictions file's attributes),
  ``predictions`` (its path) and ``info`` (free: networks, training steps, checksum, date);
- ``per_pair/<name>.csv``: pass two's per-pair table of each entry (6 significant digits);
- ``run.json``: the harness run (protocol, test set, overrides, timings), when there was one;
- ``submissions.json``: the record of every submission (name, checksum, date, test set).

A harness run replaces the entries of the methods it ran and keeps every other entry
(:func:`merge_entries`: the rows of earlier runs of other methods, and the submissions); only
:func:`remove_entries` (``benchmark/leaderboard.py remove``) or a run with ``replace=true``
removes a row. A submission replaces (with ``overwrite``) or adds its own entry.

Timings are measurements, not results: an entry whose results (every per-pair value but the
timings, the summary, the curves and the attributes) equal those already recorded keeps the
recorded timings (:func:`keep_timings`), so a rerun that moves no result rewrites no file.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import jsonio
from ..errors import Corri2pError, InputError
from ..filehash import sha256_file
from ..locks import folder_lock
from ..logs import get_logger
from ..safewrite import atomic_text
from .predictions import checked_test_set, limits_of, read_predictions
from .score import Scores, score_predictions

__all__ = ["Entry", "load_entries", "save_entries", "read_run", "write_run", "submit",
           "submission_groups", "protocol_of", "SOURCES", "TIMINGS", "merge_entries",
           "keep_timings", "same_results", "remove_entries", "check_name",
           "submission_attrs"]

log = get_logger(__name__)

SOURCES = ("method", "submission")
RESULTS = "results.json"
SUBMISSIONS = "submissions.json"
RUN = "run.json"
# predictions-file attributes that name paths of one machine: not kept in results.json
MACHINE_ATTRS = ("test_file", "runs")
# the measured times of an entry: per-pair columns and summary keys of the same names; and
# its measured attributes (Table IV's memory and the device it was measured on)
TIMINGS = ("time_net_s", "time_solver_s")
MEASURED_ATTRS = ("peak_memory_mb", "device")


@dataclass
class Entry:
    """One scored row source of a leaderboard folder (see module doc)."""

    name: str
    label: str
    source: str
    groups: tuple[str, ...]
    test_set: str
    scores: Scores
    attrs: dict[str, Any] = field(default_factory=dict)
    predictions: str = ""
    info: dict[str, Any] = field(default_factory=dict)


def _curves_to_json(curves: dict[str, np.ndarray]) -> dict[str, Any]:
    return {k: np.asarray(v).tolist() for k, v in curves.items()}


def save_entries(folder: str | Path, entries: list[Entry]) -> Path:
    """Write ``results.json`` and ``per_pair/<name>.csv`` of ``entries`` (the whole set: an
    entry not given is dropped, with its per-pair CSV)."""
    folder = Path(folder)
    (folder / "per_pair").mkdir(parents=True, exist_ok=True)
    doc: dict[str, Any] = {}
    for e in entries:
        if e.source not in SOURCES:
            raise ValueError(f"{e.name}: source {e.source!r} is not one of {SOURCES}")
        doc[e.name] = {"label": e.label, "source": e.source, "groups": list(e.groups),
                       "test_set": e.test_set, "summary": e.scores.summary,
                       "curves": _curves_to_json(e.scores.curves), "attrs": e.attrs,
                       "predictions": e.predictions, "info": e.info}
        atomic_text(folder / "per_pair" / f"{e.name}.csv",
                    e.scores.per_pair.to_csv(index=False, float_format="%.6g"))
    path = folder / RESULTS
    before = jsonio.loads(path.read_text(), path) if path.is_file() else {}
    atomic_text(path, jsonio.dumps(doc, indent=1))
    for name in set(before) - set(doc):  # (after the new list is in place) its dropped CSVs
        (folder / "per_pair" / f"{name}.csv").unlink(missing_ok=True)
    return path


def _results_text(e: Entry) -> tuple[str, str]:
    """An entry's results without its timings, as they are written: the per-pair table
    (6 significant digits) and the summary, curves and attributes (JSON)."""
    table = e.scores.per_pair.drop(columns=[c for c in TIMINGS if c in e.scores.per_pair])
    rest = {"summary": {k: v for k, v in e.scores.summary.items() if k not in TIMINGS},
            "curves": _curves_to_json(e.scores.curves),
            "attrs": {k: v for k, v in e.attrs.items() if k not in MEASURED_ATTRS},
            "groups": list(e.groups), "test_set": e.test_set}
    return (table.to_csv(index=False, float_format="%.6g"),
            jsonio.dumps(rest, sort_keys=True))


def same_results(a: Entry, b: Entry) -> bool:
    """True when ``a`` and ``b`` have the same results, timings aside, as written."""
    return _results_text(a) == _results_text(b)


def keep_timings(new: Entry, old: Entry) -> Entry | None:
    """``new`` with the timings of ``old`` (per pair and in the summary) and its measured
    attributes (:data:`MEASURED_ATTRS`) when their results are the same
    (:func:`same_results`), else None."""
    if not same_results(new, old):
        return None
    per_pair = new.scores.per_pair.copy()
    for c in TIMINGS:
        if c in per_pair and c in old.scores.per_pair:
            per_pair[c] = old.scores.per_pair[c].to_numpy()
    summary = dict(new.scores.summary)
    for k in TIMINGS:
        if k in summary and k in old.scores.summary:
            summary[k] = old.scores.summary[k]
    from dataclasses import replace

    attrs = {**new.attrs, **{k: old.attrs[k] for k in MEASURED_ATTRS if k in old.attrs}}
    return replace(new, scores=Scores(per_pair, summary, new.scores.curves), attrs=attrs)


def merge_entries(old: list[Entry], new: list[Entry], drop: set[str] = frozenset()
                  ) -> list[Entry]:
    """The entries of a folder after a harness run gave ``new``: each old entry of a name in
    ``new`` replaced in its place, the others kept but those named in ``drop``, the new names
    after them in their order. A submission of a name the run gave is replaced by the run's
    method."""
    by_name = {e.name: e for e in new}
    out = [by_name.pop(e.name) if e.name in by_name else e for e in old
           if e.name in by_name or e.name not in drop]
    return out + list(by_name.values())


def remove_entries(folder: str | Path, names: list[str]) -> list[str]:
    """Remove the entries ``names`` (methods or submissions) from a leaderboard folder, with
    their per-pair CSVs and their names in ``run.json``'s methods; return the names removed.
    ``submissions.json`` keeps its record of a removed submission. An unknown name raises,
    naming the folder's entries."""
    folder = Path(folder)
    entries = load_entries(folder)
    have = [e.name for e in entries]
    unknown = [n for n in names if n not in have]
    if unknown:
        from ..errors import did_you_mean

        raise Corri2pError(f"{folder}: no row {unknown[0]!r}{did_you_mean(unknown[0], have)}; "
                           f"its rows: {', '.join(have) or 'none'}")
    if not set(have) - set(names):
        raise Corri2pError(f"{folder}: removing {', '.join(names)} would leave no row; delete "
                           "the folder instead")
    save_entries(folder, [e for e in entries if e.name not in names])
    run = read_run(folder)
    if run.get("methods"):
        run["methods"] = [m for m in run["methods"] if m not in names]
        write_run(folder, run)
    return [n for n in have if n in names]


def load_entries(folder: str | Path) -> list[Entry]:
    """The entries of a leaderboard folder, in their order ([] when it has none)."""
    folder = Path(folder)
    path = folder / RESULTS
    if not path.is_file():
        return []
    doc = jsonio.loads(path.read_text(), path)
    out = []
    for name, d in doc.items():
        csv = folder / "per_pair" / f"{name}.csv"
        if not csv.is_file():
            raise InputError(csv, f"missing: {path} lists {name!r}")
        curves = jsonio.nan_for_null(d.get("curves", {}))
        scores = Scores(pd.read_csv(csv), jsonio.nan_for_null(d["summary"]),
                        {k: np.asarray(v, dtype=float) for k, v in curves.items()})
        attrs = d.get("attrs", {})
        if d["source"] == "submission":  # recorded by an older suite: only what reads back
            attrs = _readable_attrs(path, name, attrs)
        out.append(Entry(name, d["label"], d["source"], tuple(d["groups"]), d["test_set"],
                         scores, attrs, d.get("predictions", ""), d.get("info", {})))
    return out


def _readable_attrs(path: Path, name: str, attrs: Any) -> dict[str, Any]:
    """A recorded submission's attributes that :func:`submission_attrs` accepts; one it
    refuses (stored by an older suite) is left out, saying so, so that it breaks no table."""
    if not isinstance(attrs, dict):
        return {}
    out = {}
    for k, v in attrs.items():
        try:
            out.update(submission_attrs(path, {k: v}))
        except InputError as e:
            log.warning("%s: submission %r: %s; left out of the tables", path, name, e.problem)
    return out


def read_run(folder: str | Path) -> dict[str, Any]:
    """``run.json`` of a leaderboard folder ({} when absent)."""
    path = Path(folder) / RUN
    return jsonio.loads(path.read_text(), path) if path.is_file() else {}


def write_run(folder: str | Path, run: dict[str, Any]) -> Path:
    return atomic_text(Path(folder) / RUN, jsonio.dumps(run, indent=2))


def protocol_of(test_file: str | Path, dataset: str, profile: str) -> dict[str, Any]:
    """The protocol card of a test set: dataset, the paper's dataset key, perturbation, points
    per cloud, image size, profile."""
    from ..data.pairs import PERTURBATION, PairFile

    with PairFile(test_file) as f:
        attrs = f.attrs
    return {"dataset": dataset, "paper_key": "nuscenes" if "nuscenes" in dataset else "kitti",
            "perturbation": PERTURBATION, "points": attrs.get("num_points"),
            "image": "x".join(str(x) for x in attrs.get("crop_hw", attrs.get("image_hw", []))),
            "profile": profile}


def submission_groups(fields: set[str], attrs: dict[str, Any]) -> tuple[str, ...]:
    """The tables and figures a predictions file can join: Table I and Figs. 6 and 8 from
    ``T_est`` alone; Table IV with per-pair timings; Table V with ``pc_overlap``; Fig. 7a with
    the correspondence fields."""
    groups = ["table1"]
    if {"time_net_s", "time_solver_s"} & fields or "size_mb" in attrs:
        groups.append("table4")
    if "pc_overlap" in fields:
        groups.append("table5")
    if {"corr_point_index", "corr_uv"} <= fields:
        groups.append("fig7")
    return tuple(groups)


NAME_MAX = 100  # characters of a submission's name (its label in the tables)
SLUG_MAX = 64  # characters of its slug (its row key and file names)
TEXT_ATTR_MAX = 200  # characters of a text attribute kept in results.json
# the attributes of a predictions file that the tables read as numbers, with their bounds
NUMERIC_ATTRS = {"num_params": (0.0, 1e13), "size_mb": (0.0, 1e7), "gflops": (0.0, 1e9),
                 "peak_memory_mb": (0.0, 1e9), "num_points": (1.0, 1e9),
                 "grid_stride": (1.0, 1e4), "predictions_version": (1.0, 1e3)}
TEXT_ATTRS = ("method", "network", "device", "label", "family", "protocol", "pipeline")


def check_name(name: str) -> str:
    """A submission's ``--name``, checked: printable text of at most :data:`NAME_MAX`
    characters (any script), at least one letter or digit; a line break or control character
    is refused in one line (it would split a table row). Returns it stripped."""
    import unicodedata

    text = name.strip()
    # control characters, line / paragraph separators, bidi overrides and the BOM (the
    # zero-width joiners of Persian, Indic and emoji names are allowed)
    bidi = {chr(c) for c in (*range(0x202A, 0x202F), *range(0x2066, 0x206A), 0xFEFF)}
    bad = [c for c in text if unicodedata.category(c) in ("Cc", "Zl", "Zp") or c in bidi]
    if bad:
        raise Corri2pError(f"--name {name!r}: holds a line break or control character "
                           f"({bad[0]!r}); a name is one line of text")
    if len(text) > NAME_MAX:
        raise Corri2pError(f"--name: {len(text)} characters; a name has at most {NAME_MAX}")
    if not any(c.isalnum() for c in text):
        raise Corri2pError(f"--name {name!r}: needs at least one letter or digit")
    return text


def _slug(name: str) -> str:
    """The row key and file name of a submission: its name in ``[a-z0-9_]``; a name with no
    Latin letter or digit (another script), or one too long, is keyed by a hash of itself."""
    import hashlib
    import re

    slug = re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")
    digest = hashlib.blake2b(name.encode(), digest_size=4).hexdigest()
    if not slug:
        return f"submission_{digest}"
    if len(slug) > SLUG_MAX:
        return f"{slug[:SLUG_MAX - 9].rstrip('_')}_{digest}"
    return slug


def submission_attrs(path: str | Path, attrs: dict[str, Any]) -> dict[str, Any]:
    """The attributes of a submitted file that are stored with its row, typed and bounded:
    the numbers the tables read (:data:`NUMERIC_ATTRS`) must be finite numbers within their
    bounds (refused in one line otherwise: a text where a number belongs would break every
    later page); other attributes are kept when they are booleans, finite numbers or text of
    at most :data:`TEXT_ATTR_MAX` printable characters, and left out otherwise."""
    import math
    import re

    out: dict[str, Any] = {}
    for k, v in attrs.items():
        if k in MACHINE_ATTRS or not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", str(k)):
            continue
        if k in NUMERIC_ATTRS:
            lo, hi = NUMERIC_ATTRS[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(path, f"attribute {k}={v!r} is not a number")
            if not (math.isfinite(v) and lo <= v <= hi):
                raise InputError(path, f"attribute {k}={v!r} is out of range [{lo:g}, {hi:g}]")
            out[k] = v
        elif isinstance(v, bool) or (isinstance(v, (int, float)) and math.isfinite(v)):
            out[k] = v
        elif isinstance(v, str) and len(v) <= TEXT_ATTR_MAX and v.isprintable():
            out[k] = v
        elif k in TEXT_ATTRS:
            raise InputError(path, f"attribute {k}: not one line of text of at most "
                                   f"{TEXT_ATTR_MAX} characters")
    return out


def submit(folder: str | Path, predictions: str | Path, test_file: str | Path, name: str,
           overwrite: bool = False, reserved: tuple[str, ...] = ()) -> Entry:
    """Score an outside predictions file on ``test_file`` and add its entry to the leaderboard
    folder (replace one of the same name with ``overwrite``); record it in
    ``submissions.json``.

    The file must carry the ``test_set`` attribute of ``test_file``
    (:func:`~corri2p.eval.predictions.checked_test_set`: its fingerprint, and a test file
    whose recorded one disagrees with its content is refused): a file of another test set
    (other pairs, other frozen poses) is refused, as is a folder whose harness run used
    another test set. ``reserved``: names taken by methods (a submission cannot take one).
    """
    folder, predictions, test_file = Path(folder), Path(predictions), Path(test_file)
    name = check_name(name)
    slug = _slug(name)
    if slug in reserved:
        raise Corri2pError(f"--name {name!r}: {slug!r} is the name of a shipped method; "
                           "choose another")
    pred = read_predictions(predictions, limits_of(test_file))
    want = checked_test_set(test_file)
    have = pred.attrs.get("test_set")
    if have is None:
        raise InputError(predictions, "no test_set attribute: a submission must name its test "
                                      "set (docs/FORMAT.md shows how to compute it)")
    if have != want:
        raise InputError(predictions, f"made on another test set (test_set {str(have)[:12]}..., "
                                      f"{test_file} is {want[:12]}...): predict the pairs of "
                                      "this test file")
    # one writer at a time (corri2p.locks): a concurrent submission waits, then adds its row
    with folder_lock(folder, "adding a submission"):
        return _record(folder, predictions, test_file, name, slug, overwrite, pred, want)


def _record(folder: Path, predictions: Path, test_file: Path, name: str, slug: str,
            overwrite: bool, pred: Any, want: str) -> Entry:
    """Score ``pred`` and add its entry and record to ``folder`` (its lock held)."""
    run = read_run(folder)
    if (run and "test_set" not in run) or (not (folder / RESULTS).is_file()
                                           and any(folder.glob("table*.csv"))):
        raise Corri2pError(f"{folder}: made by an older version of the suite (no scored "
                           "results); rerun benchmark/run.py into it first")
    if run.get("test_set") not in (None, want):
        raise InputError(test_file, f"is not the test set of {folder} (its run used "
                                    f"{str(run['test_set'])[:12]}...)")
    mine = protocol_of(test_file, folder.name, "")
    theirs = run.get("protocol") or {}
    for key in ("points", "image"):  # the same pairs and poses, prepared at another profile
        if theirs and theirs.get(key) != mine.get(key):
            raise InputError(test_file, f"{key} {mine.get(key)} differs from the "
                                        f"{theirs.get(key)} of {folder}'s test set")
    entries = load_entries(folder)
    old = [e for e in entries if e.name == slug]
    if old and old[0].source != "submission":
        raise Corri2pError(f"--name {name!r}: {slug!r} is a method of this leaderboard")
    checksum = sha256_file(predictions)
    if old and not overwrite:
        raise Corri2pError(f"{folder}: a submission {slug!r} exists; pass --overwrite to "
                           "replace it")
    # a harness run on the first n test pairs: a submission is scored on the same n
    scores = score_predictions(pred, test_file, int(run.get("max_test_pairs") or 0) or None)
    fields = set(pred.extra)
    attrs = submission_attrs(predictions, pred.attrs)
    date = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    entry = Entry(slug, name, "submission", submission_groups(fields, attrs), want, scores,
                  attrs, str(predictions), {"checksum": checksum, "date": date,
                                            "protocol": {k: mine.get(k) for k in
                                                         ("points", "image")}})
    entries = [entry if e.name == slug else e for e in entries] if old else [*entries, entry]
    folder.mkdir(parents=True, exist_ok=True)
    # the record first, the row second: a submit cut off between them leaves a record without
    # a row, and its rerun (no row of that name yet) completes it
    log_path = folder / SUBMISSIONS
    log = jsonio.loads(log_path.read_text(), log_path) if log_path.is_file() else []
    log = [r for r in log if r["name"] != slug]
    log.append({"name": slug, "label": name, "predictions_sha256": checksum, "date": date,
                "test_set": want, "predictions": predictions.name,
                "groups": list(entry.groups)})
    atomic_text(log_path, jsonio.dumps(log, indent=2))
    save_entries(folder, entries)
    if not run:  # a folder without a harness run: its protocol is the test file's
        write_run(folder, {"protocol": protocol_of(test_file, folder.name, ""),
                           "test_file": str(test_file), "test_set": want})
    return entry
