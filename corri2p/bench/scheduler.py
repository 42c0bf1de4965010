"""The harness's scheduler: which methods predict together, in what order, on how many
processes.

- :func:`share_groups`: methods that share a trained network predict in one job (the network
  runs once a pair), split where one job would hold more than its share of the work;
- :func:`longest_first`: jobs by their last run's seconds, so that no long job starts last;
- :func:`run_jobs`: the jobs in this process or in spawned processes, each job a picklable
  dataclass (no positional tuples cross the process boundary).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

from tqdm import tqdm

__all__ = ["Job", "share_groups", "longest_first", "predict_seconds", "run_jobs", "stage_line"]

A = TypeVar("A")


@dataclass(frozen=True)
class Job(Generic[A]):
    """One unit of work for a process: what the progress bar says, and its argument."""

    desc: str
    arg: A
    name: str = ""  # what its last duration is recorded under (default: desc)


def share_groups(networks: dict[str, tuple[str, ...]], seconds: dict[str, float], jobs: int
                 ) -> list[list[str]]:
    """The methods (``networks``: method -> its network run folders) in prediction jobs:
    methods that share a network run go in one job (:func:`corri2p.methods.predict_group`
    runs a shared network once a pair), unless that job would take more than
    ``1 / jobs`` of all the ``seconds`` (the last run's, :func:`predict_seconds`; a method
    without one counts as the mean of those known, 1 without any): such a job is split into
    parts of balanced seconds (largest first onto the least loaded part), so that every
    process still has work. Methods keep their order in a job, jobs the order of their first
    method."""
    names = list(networks)
    parent = {n: n for n in names}

    def root(n: str) -> str:
        while parent[n] != n:
            parent[n] = n = parent[parent[n]]
        return n

    owner: dict[str, str] = {}
    for n in names:
        for run in networks[n]:
            if run in owner:
                parent[root(n)] = root(owner[run])
            else:
                owner[run] = n
    groups: dict[str, list[str]] = {}
    for n in names:
        groups.setdefault(root(n), []).append(n)
    known = [seconds[n] for n in names if math.isfinite(seconds.get(n, math.inf))]
    default = sum(known) / len(known) if known else 1.0
    cost = {n: seconds[n] if math.isfinite(seconds.get(n, math.inf)) else default
            for n in names}
    cap = sum(cost.values()) / max(1, jobs)
    out: list[list[str]] = []
    for members in groups.values():
        total = sum(cost[n] for n in members)
        k = min(len(members), max(1, math.ceil(total / cap - 1e-9))) if cap > 0 else 1
        parts: list[list[str]] = [[] for _ in range(k)]
        load = [0.0] * k
        for n in sorted(members, key=lambda n: -cost[n]):  # stable: ties keep their order
            i = load.index(min(load))
            parts[i].append(n)
            load[i] += cost[n]
        out += [sorted(p, key=names.index) for p in parts if p]  # 0 s methods leave gaps
    return sorted(out, key=lambda p: names.index(p[0]))


def longest_first(jobs: Sequence[Job[A]], seconds: dict[str, float]) -> list[Job[A]]:
    """``jobs`` by the ``seconds`` their names took last time, longest first; a job without a
    time counts as the longest; ties keep their order."""
    return sorted(jobs, key=lambda j: -seconds.get(j.name or j.desc, math.inf))


def predict_seconds(results: Path) -> dict[str, float]:
    """Per method, the seconds its predictions took in the leaderboard's last run (the pairs
    times its mean network and solver times per pair); {} without a readable file. Only
    orders the jobs: a method it lacks counts as the longest."""
    try:
        data = json.loads(results.read_text())
        out = {}
        for name, e in data.items():
            s = e.get("summary", {})
            if all(k in s for k in ("n_pairs", "time_net_s", "time_solver_s")):
                t = float(s["n_pairs"]) * (float(s["time_net_s"]) + float(s["time_solver_s"]))
                if math.isfinite(t):
                    out[name] = t
        return out
    except (OSError, ValueError, TypeError, AttributeError, KeyError):
        return {}


def run_jobs(fn: Callable[[A], int | None], jobs: Sequence[Job[A]], n_jobs: int,
             bar: tqdm, on_done: Callable[[Job[A]], None] | None = None) -> None:
    """Run ``fn(job.arg)`` for each job: in this process, or in ``n_jobs`` spawned processes
    (each keeps its own torch threads setting; a failure stops the run). ``fn`` returns the
    number of the bar's stages it did (None: one); ``on_done`` is called with each finished
    job (e.g. to log a line per stage, so progress shows when stderr is not a terminal)."""
    if n_jobs <= 1 or len(jobs) <= 1:
        for job in jobs:
            bar.set_description(job.desc)
            bar.update(fn(job.arg) or 1)
            if on_done is not None:
                on_done(job)
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    with ProcessPoolExecutor(n_jobs, mp_context=mp.get_context("spawn")) as pool:
        pending = {pool.submit(fn, job.arg): job for job in jobs}
        bar.set_description(", ".join(j.desc for j in list(pending.values())[:n_jobs]))
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                job = pending.pop(fut)
                bar.update(fut.result() or 1)  # re-raises the job's error here
                if on_done is not None:
                    on_done(job)
            if pending:
                bar.set_description(", ".join(j.desc for j in list(pending.values())[:n_jobs]))


def stage_line(bar: tqdm) -> Callable[[Job[Any]], None]:
    """An ``on_done`` for :func:`run_jobs` that logs ``<desc>: done`` when ``bar`` does not
    draw (stderr is not a terminal), so that progress still shows a line per stage."""
    from ..logs import get_logger

    log = get_logger(__name__)
    return lambda job: log.info("%s: done", job.desc) if bar.disable else None
