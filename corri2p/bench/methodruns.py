"""The harness's method runs: each method's predictions (pass one, in the cache
``outputs/<dataset>/<profile>/methods/<name>-<hash(method, networks, test file)>/``) and their
scores (pass two).

A cached ``predictions.h5`` is reused only when it matches the ``.sha256`` record written
beside it and was predicted with the very networks the run uses now: ``networks.json`` beside
it records the sha256 of each network's ``model.pt`` (the folder's key names each network by
its training identity, which two trainings of one identity share, e.g. a zoo entry replaced by
a network trained on another machine). A run of the first ``max_test_pairs`` pairs reuses a
full run's file when one is made (its first pairs are the same predictions).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from omegaconf import DictConfig
from tqdm import tqdm

from .. import jsonio
from ..conf import conf_hash, conf_to_dict, save_conf
from ..filehash import checksum_matches, sha256_file
from ..logs import get_logger
from ..safewrite import atomic_write
from .netcache import NetworkRun, train_seconds, train_steps
from .scheduler import (
    Job,
    longest_first,
    predict_seconds,
    run_jobs,
    share_groups,
    stage_line,
)

if TYPE_CHECKING:
    from ..eval.results import Entry
    from ..methods.config import Method

__all__ = ["MethodRun", "PredictSpec", "PredictJob", "NETWORKS_RECORD", "method_run",
           "model_digests", "cpu_threads", "predict_missing", "prediction_jobs", "ordered_jobs",
           "predict_job", "score_run"]

log = get_logger(__name__)


@dataclass
class MethodRun:
    """One method of a run: its options, its network runs by role, its predictions folder,
    whether that is a full run's (scored on its first pairs) and whether this run predicts."""

    method: Method
    options: dict[str, Any]
    networks: dict[str, NetworkRun]
    folder: Path
    reused_full: bool = False
    predict: bool = False

    @property
    def predictions(self) -> Path:
        return self.folder / "predictions.h5"


@dataclass(frozen=True)
class PredictSpec:
    """What a prediction process needs of one method: its config file and protocol, its
    options, its network run folders by role, the predictions file to write and the sha256
    of each network's ``model.pt`` (recorded beside the file once it is written)."""

    config: str
    protocol: str
    options: dict[str, Any]
    runs: dict[str, str]
    out: str
    models: dict[str, str]


# beside a method's predictions.h5: the sha256 of each network's model.pt it was predicted with
NETWORKS_RECORD = "networks.json"


@dataclass(frozen=True)
class PredictJob:
    """Methods predicted at once in one process (:func:`share_groups`), on one test file."""

    methods: tuple[PredictSpec, ...]
    test_file: str
    device: str
    max_pairs: int | None
    threads: int


# the code a method's predictions depend on besides its networks (which are valid by their
# behaviour): its family module, the pipelines, samplers, solvers and pass one, the data
# feeding and geometry; predictions are cheap, so they are keyed by these files' bytes
PREDICTION_FILES = ("methods", "solvers", "eval/predictions.py", "data/pairs.py",
                    "data/cloud.py", "geometry.py", "exact.py")


def prediction_code(method: Method) -> str:
    """sha256 of :data:`PREDICTION_FILES` and the method's family module (a contributor's
    own too): an edit to any of them predicts again."""
    from .netzoo import PACKAGE, family_module

    h = hashlib.sha256()
    for name in PREDICTION_FILES:
        p = PACKAGE / name
        for f in sorted(p.rglob("*.py")) if p.is_dir() else [p]:
            h.update(str(f.relative_to(PACKAGE)).encode() + b"\0" + f.read_bytes() + b"\0")
    h.update(sha256_file(family_module(method)).encode())
    return h.hexdigest()


def method_run(m: Method, options: dict[str, Any], networks: dict[str, NetworkRun],
               conf: DictConfig, out_root: Path, test_fingerprint: str) -> MethodRun:
    """The method run of ``m`` (its cache folder by key) and whether it must predict."""
    what = {"family": m.family.name, "pipeline": m.pipeline, "options": options,
            "code": prediction_code(m), "networks": {r: n.key for r, n in networks.items()},
            "test": test_fingerprint}
    key = conf_hash({**what, "max_pairs": conf.max_test_pairs})
    folder = out_root / "methods" / f"{m.name}-{key}"
    retrained = any(n.train for n in networks.values())
    fresh = conf.overwrite or conf.overwrite_eval or retrained
    run = MethodRun(m, options, networks, folder)
    if conf.max_test_pairs and not fresh:
        # the predictions of every pair hold those of the first n: reuse them if made
        full = out_root / "methods" / f"{m.name}-{conf_hash({**what, 'max_pairs': 0})}"
        if checksum_matches(full / "predictions.h5") and _predicted_with(
                full / "predictions.h5", networks, say=False):
            run.folder, run.reused_full = full, True
            return run
    run.predict = fresh or not (_reusable_predictions(run.predictions)
                                and _predicted_with(run.predictions, networks))
    return run


def _reusable_predictions(path: Path) -> bool:
    if not path.is_file():
        return False
    if checksum_matches(path):
        return True
    log.info("%s: has no checksum record or does not match it; predicting again", path)
    return False


def model_digests(networks: dict[str, NetworkRun]) -> dict[str, str]:
    """The sha256 of each network's ``model.pt``, by role."""
    out = {}
    for role, n in networks.items():
        model = n.folder / "model.pt"
        st = model.stat()
        out[role] = _sha256_of(str(model.resolve()), st.st_mtime_ns, st.st_size)
    return out


@functools.lru_cache(maxsize=256)
def _sha256_of(path: str, mtime_ns: int, size: int) -> str:
    """:func:`sha256_file`, once per file version in a process (a robustness run asks for
    each network once per derived set)."""
    return sha256_file(path)


def _predicted_with(predictions: Path, networks: dict[str, NetworkRun], say: bool = True
                    ) -> bool:
    """Whether ``predictions`` were predicted with ``networks``' very models: by the record
    beside them (:data:`NETWORKS_RECORD`). A file from before the records is adopted (and
    recorded) when it was written after every model it uses; otherwise, or when a model's
    sha256 is not the recorded one, it is predicted again, and the log says why (``say``)."""
    now = model_digests(networks)
    record = predictions.with_name(NETWORKS_RECORD)
    try:
        then = json.loads(record.read_text())
    except FileNotFoundError:
        written = predictions.stat().st_mtime_ns
        if all(_changed_ns(n.folder / "model.pt") <= written for n in networks.values()):
            _write_record(record, now)
            return True
        if say:
            log.info("%s: has no record of its networks and a network's model.pt is newer; "
                     "predicting again", predictions)
        return False
    except (OSError, ValueError):
        then = None
    if then == now:
        return True
    if not say:
        return False
    if not isinstance(then, dict):
        log.info("%s: cannot be read; predicting again", record)
        return False
    moved = [f"{r} ({networks[r].folder.name}: model.pt {str(then.get(r))[:12]}... then, "
             f"{now[r][:12]}... now)" for r in now if then.get(r) != now[r]]
    log.info("%s: predicted with other networks: %s; predicting again", predictions,
             "; ".join(moved) or "other roles")
    return False


def _changed_ns(path: Path) -> int:
    """When ``path`` last changed: its mtime, or its ctime where later (a copy that keeps the
    mtime, ``cp -p`` or ``shutil.copy2``, still sets the ctime)."""
    st = path.stat()
    return max(st.st_mtime_ns, st.st_ctime_ns)


def _write_record(record: Path, models: dict[str, str]) -> None:
    atomic_write(record, lambda fh: fh.write((json.dumps(models, sort_keys=True) + "\n").encode()))


def _spec(run: MethodRun, data: Path, test_fingerprint: str) -> PredictSpec:
    """Write the method's ``conf.yaml`` into its folder; the spec of its prediction job."""
    m = run.method
    run.folder.mkdir(parents=True, exist_ok=True)
    # the old record goes before the file is made again: killed between the new file and its
    # record, the next run goes by the files' times, never by the old networks' record
    run.predictions.with_name(NETWORKS_RECORD).unlink(missing_ok=True)
    save_conf({"method": m.name, "config": conf_to_dict(m.conf), "path": str(m.path),
               "options": run.options,
               "networks": {r: conf_to_dict(n.tconf) for r, n in run.networks.items()},
               "network_runs": {r: str(n.folder) for r, n in run.networks.items()},
               "data": str(data), "test_fingerprint": test_fingerprint},
              run.folder / "conf.yaml")
    return PredictSpec(str(m.path), m.protocol, run.options,
                       {r: str(n.folder) for r, n in run.networks.items()},
                       str(run.predictions), model_digests(run.networks))


def predict_missing(runs: list[MethodRun], conf: DictConfig, data: Path, test_file: Path,
                    test_fingerprint: str, lb: Path, bar: tqdm) -> None:
    """Predict every method run that must: in jobs of methods sharing networks
    (:func:`share_groups`), the longest first, ``conf.jobs`` processes at once."""
    jobs = prediction_jobs(runs, conf, data, test_file, test_fingerprint, lb)
    run_jobs(predict_job, ordered_jobs(jobs, conf.jobs), conf.jobs, bar, stage_line(bar))


def prediction_jobs(runs: list[MethodRun], conf: DictConfig, data: Path, test_file: Path,
                    test_fingerprint: str, lb: Path, seconds: dict[str, float] | None = None,
                    label: str = "") -> list[tuple[float, Job[PredictJob]]]:
    """The prediction jobs of :func:`predict_missing` with the seconds each took last time
    (``seconds``, per method: by default read from ``lb``'s results; inf where unknown);
    ``label`` is added to each job's description (e.g. the test set's name)."""
    todo = {r.method.name: (r, _spec(r, data, test_fingerprint)) for r in runs if r.predict}
    if seconds is None:
        seconds = predict_seconds(lb / "results.json")
    jobs = []
    for names in share_groups({n: tuple(sorted(s.runs.values())) for n, (_, s) in todo.items()},
                              seconds, conf.jobs):
        desc = names[0] + (f" (+{len(names) - 1} sharing its networks)" if len(names) > 1 else "")
        job = PredictJob(tuple(todo[n][1] for n in names), str(test_file), conf.device,
                         conf.max_test_pairs or None, conf.threads)
        jobs.append((sum(seconds.get(n, math.inf) for n in names),
                     Job(f"predict {desc}{f' on {label}' if label else ''}", job)))
    return jobs


def ordered_jobs(jobs: list[tuple[float, Job[PredictJob]]], n_jobs: int
                 ) -> list[Job[PredictJob]]:
    """``jobs`` (seconds, job) in the order to run them: with more than one process the
    longest first, so that no long job starts last and runs alone."""
    ordered = [j for _, j in jobs]
    if n_jobs > 1:
        ordered = longest_first(ordered, {j.desc: s for s, j in jobs})
    return ordered


@contextmanager
def cpu_threads(n: int) -> Iterator[None]:
    """Compute with ``n`` threads in torch's, OpenCV's and numpy's BLAS pool, restored after.
    OpenBLAS starts a thread per core of its own, so two prediction processes on 2 cores ran
    4 BLAS threads: a DeepI2P job of 40 pairs took 16.4 to 17.1 s of CPU time against 9.6 to
    10.3 s with one, for the same bits (docs/ROBUSTNESS.md). scipy's own OpenBLAS, which the
    solvers load later, keeps its default: limiting every OpenBLAS (``OPENBLAS_NUM_THREADS=1``)
    took the same time and gave the same bits."""
    import cv2
    from threadpoolctl import threadpool_limits

    before = torch.get_num_threads(), cv2.getNumThreads()
    torch.set_num_threads(n)
    cv2.setNumThreads(n)
    try:
        with threadpool_limits(n, user_api="blas"):
            yield
    finally:
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])


def predict_job(job: PredictJob) -> int:
    """Predict a job of :func:`share_groups` (its methods at once); returns how many."""
    from ..methods import load_method
    from ..methods.predict import PredictTask, predict_group

    # the parent loaded and checked the methods; this process only predicts with them
    tasks = [PredictTask(load_method(s.config, check_training=False).under(s.protocol),
                         s.runs, s.out, s.options) for s in job.methods]
    with cpu_threads(job.threads) if job.device == "cpu" and job.threads else nullcontext():
        predict_group(tasks, job.test_file, device=job.device, max_pairs=job.max_pairs)
    for s in job.methods:  # written: record the networks they were predicted with
        _write_record(Path(s.out).with_name(NETWORKS_RECORD), s.models)
    return len(tasks)


def score_run(run: MethodRun, conf: DictConfig, data: Path, test_file: Path, test_set: str,
              first_ids: list[str], relative: Callable[[Path], str]) -> Entry:
    """Score ``run``'s predictions (pass two): its leaderboard entry (and its
    ``summary.json``)."""
    from ..eval.predictions import read_predictions, restrict
    from ..eval.results import MACHINE_ATTRS, Entry
    from ..eval.score import score_predictions

    m = run.method
    pred = read_predictions(run.predictions)
    if run.reused_full:  # a full run's file: its first n pairs
        pred = restrict(pred, first_ids)
    scores = score_predictions(pred, test_file, conf.max_test_pairs or None)
    if not run.reused_full:  # (the full run's summary.json stays its own)
        (run.folder / "summary.json").write_text(jsonio.dumps(scores.summary, indent=2))
    attrs = {k: v for k, v in pred.attrs.items()
             if isinstance(v, (str, int, float, bool)) and k not in MACHINE_ATTRS}
    nets = run.networks
    info = {"evaluation": m.protocol,
            "networks": {r: n.folder.name for r, n in nets.items()},
            "network_source": {r: "zoo" if n.from_zoo else "trained here"
                               for r, n in nets.items()},
            "train_steps": {r: train_steps(n.tconf, n.folder, data) for r, n in nets.items()},
            "train_seconds": {r: train_seconds(n.folder) for r, n in nets.items()},
            "train_seed": {r: int(n.tconf.seed) for r, n in nets.items()},
            "config": relative(m.path)}
    if m.conf.get("seed_of"):  # this method's rows join seed_of's in the seed spread
        info["seed_of"] = str(m.conf.seed_of)
    return Entry(m.name, m.label, "method", m.groups, test_set, scores, attrs,
                 relative(run.predictions), info)
