"""The robustness run (a bench config with ``robust``: ``benchmark/run.py --preset robust``):
the run's methods with the clean run's networks, predicted and scored on every derived test set
(:mod:`corri2p.robust.derive`) of its prepared folder.

It runs the clean benchmark first (its rows are the reference of every resilience rate; with
the shipped zoo and a ``make bench`` before it, nothing is trained or predicted again), then
derives every set ``<corruption>-s<severity>`` (or reuses it, verified), ``jobs`` sets at once,
predicts every method on every set (cached like the clean predictions, by the set's checksum)
as one list of jobs over all sets, the longest first, so that the processes never wait for a
set's slowest job and load torch once, and writes each set's scored rows into
``<leaderboards>/robust/<set>/`` (``results.json``, ``per_pair/``, ``run.json``): a
leaderboard folder of its own, to which an outside method is submitted
exactly as to the clean one (``benchmark/evaluate.py --data <derived folder> --submit
<that folder>``). The reporting layer's ``robustness.{csv,md}`` reads them all
(:mod:`corri2p.report.robustness`).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from omegaconf import DictConfig
from tqdm import tqdm

from ..errors import Corri2pError
from ..locks import folder_lock
from ..logs import get_logger
from ..robust.corruptions import SEVERITIES, select_corruptions
from ..robust.derive import derive_test_set, derived_folder
from .harness import (
    Plan,
    Workspace,
    bench_out_root,
    open_workspace,
    plan_benchmark,
    resolve_method_runs,
    resolve_networks,
    score_runs,
    train_missing,
    write_results,
)
from .merge import other_rows
from .methodruns import ordered_jobs, predict_job, predict_missing, prediction_jobs
from .scheduler import Job, predict_seconds, run_jobs, stage_line

__all__ = ["robust_sets", "robust_root", "run_robustness"]

log = get_logger(__name__)


def robust_sets(conf: DictConfig) -> list[tuple[str, int]]:
    """The (corruption, severity) pairs of ``conf.robust`` (names, ``all``, or a family:
    ``pose``, ``lidar``, ``image``, ``extrinsic``) x ``conf.robust_severities``."""
    try:
        names = select_corruptions(list(conf.robust))
    except Corri2pError as e:
        raise Corri2pError(f"robust: {e}") from None
    bad = [s for s in conf.robust_severities if s not in SEVERITIES]
    if bad or not conf.robust_severities:
        raise Corri2pError(f"robust_severities: {list(conf.robust_severities)}: each must be "
                           f"one of {list(SEVERITIES)}")
    return [(n, int(s)) for n in names for s in sorted(set(conf.robust_severities))]


def robust_root(lb: Path) -> Path:
    """Where the derived sets' leaderboard folders of the folder ``lb`` live."""
    return lb / "robust"


def run_robustness(conf: DictConfig) -> Path:
    """The clean run, then every derived set (module doc); returns the clean leaderboard
    folder (its ``robust/`` holds the sets' folders)."""
    if not isinstance(conf, DictConfig):  # a BenchConf, as run_benchmark takes it
        from dataclasses import asdict

        from .harness import build_bench_conf

        conf = build_bench_conf(**asdict(conf))
    sets = robust_sets(conf)
    t0 = time.perf_counter()
    plan = plan_benchmark(conf)
    with folder_lock(bench_out_root(conf), "running the robustness benchmark"):
        ws = open_workspace(conf, plan, t0)
        networks = resolve_networks(ws, plan)
        trains = sum(n.train for n in {id(n): n for n in networks.values()}.values())
        bar = tqdm(total=trains, desc="robustness", unit="stage", dynamic_ncols=True,
                   file=sys.stderr, disable=None)
        train_missing(ws, networks, bar)
        _evaluate(ws, plan, networks, bar)
        folders = _derive(ws.data, sets, int(conf.seed), int(conf.jobs), bar)
        derived = [_derived_workspace(ws, plan, f) for f in folders]
        runs = [resolve_method_runs(w, plan, networks) for w in derived]
        seconds = predict_seconds(ws.lb / "results.json")  # the clean rows' times order the jobs
        jobs = [j for w, r in zip(derived, runs)
                for j in prediction_jobs(r, w.conf, w.data, w.test_file, w.test_fingerprint,
                                         w.lb, seconds, w.lb.name)]
        bar.total += sum(sum(x.predict for x in r) + len(r) + 1 for r in runs)
        bar.refresh()
        run_jobs(predict_job, ordered_jobs(jobs, int(conf.jobs)), int(conf.jobs), bar,
                 stage_line(bar))
        for w, r in zip(derived, runs):
            write_results(w, plan, networks, score_runs(w, r, bar), bar)
        bar.close()
    log.info("robustness: %d derived sets in %.0f s", len(sets), time.perf_counter() - t0)
    return ws.lb


def _derive(data: Path, sets: list[tuple[str, int]], seed: int, n_jobs: int, bar: tqdm
            ) -> list[Path]:
    """Derive (or reuse, verified) every set of ``sets`` of the prepared folder ``data``,
    ``n_jobs`` processes at once; their folders, in the order of ``sets``."""
    jobs = [Job(f"derive {name} s{severity}", (str(data), name, severity, seed))
            for name, severity in sets]
    bar.total += len(jobs)
    bar.refresh()
    run_jobs(_derive_one, jobs, n_jobs, bar, stage_line(bar))
    return [derived_folder(data, name, severity, seed) for name, severity in sets]


def _derive_one(arg: tuple[str, str, int, int]) -> int:
    """One derivation of :func:`_derive` (a process's job)."""
    data, name, severity, seed = arg
    derive_test_set(data, name, severity, seed, progress=False)
    return 1


def _derived_workspace(ws: Workspace, plan: Plan, folder: Path) -> Workspace:
    """``ws`` with the derived set of ``folder`` as its test set and its own leaderboard
    folder."""
    from ..eval.predictions import checked_test_set

    test = folder / "test.h5"
    test_set = checked_test_set(test)
    lb = robust_root(ws.lb) / folder.name
    others, dropped = other_rows(lb, {m.name for m in plan.methods}, test_set, ws.conf)
    checksum = json.loads((folder / "manifest.json").read_text())["checksums"]["test.h5"]
    return replace(ws, lb=lb, test_path=test, test_fingerprint=checksum, test_set=test_set,
                   others=others, dropped=dropped, skipped=[])


def _evaluate(ws: Workspace, plan: Plan, networks: dict, bar: tqdm) -> None:
    """Predict (what is missing), score and record every method of ``plan`` on ``ws``'s
    test set."""
    runs = resolve_method_runs(ws, plan, networks)
    bar.total += sum(r.predict for r in runs) + len(runs) + 1  # predict, score, results
    bar.refresh()
    predict_missing(runs, ws.conf, ws.data, ws.test_file, ws.test_fingerprint, ws.lb, bar)
    entries = score_runs(ws, runs, bar)
    write_results(ws, plan, networks, entries, bar)
