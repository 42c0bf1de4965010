"""The resumable, parallel, sharded engine shared by every prep step (KITTI, nuScenes).

A prep step is a list of :class:`Task` (one raw frame each, assigned to a split) and a
top-level function ``process(task, params) -> list[pair]`` that may raise
:class:`~corri2p.errors.InputError` for bad input. The engine

1. refuses to touch an output folder holding different work unless ``overwrite`` (the
   fingerprint covers the parameters, the task list, the pair format version and
   :data:`PREP_VERSION`), and reuses a
   finished one only after verifying its files against the manifest (:func:`verify_outputs`);
2. runs the tasks of this shard in a process pool (or in-process with ``workers=0``), writing
   each task's result atomically to ``OUT/.staging/<task id>.npz`` (or a ``.skip.json`` with the
   file and the reason of an :class:`~corri2p.errors.InputError`), so a killed run, even by
   ``kill -9``, loses at most the tasks in flight and a rerun of the same command continues
   where it stopped (a staged file that does not read back is redone). Any other exception is
   a bug: it stops the run with its traceback;
3. once every task of every shard is staged, assembles ``train.h5`` / ``test.h5`` in task order
   (so output never depends on worker count, shard count or completion order), records the
   test set's fingerprint (``test_set``: attribute of ``test.h5``, first line of
   ``test_poses.csv``), writes ``test_poses.csv`` and ``manifest.json``, and removes the
   staging folder.

Every random choice of a task must be seeded from ``(seed, pair_id)`` so that a task's result is
a pure function of its inputs.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import multiprocessing as mp
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from .. import __version__
from ..errors import Corri2pError, InputError
from ..filehash import sha256_file, test_set_digest
from ..locks import folder_lock, try_lock, writable
from ..logs import get_logger
from ..safewrite import atomic_text, atomic_write
from .pairs import FIELDS, FORMAT_VERSION, PairWriter

__all__ = ["Task", "PrepResult", "run_prep", "run_preset_prep", "SkippedFramesError",
           "Filtered", "verify_outputs"]

STAGING = ".staging"
# what a prepared folder holds beyond the pair format; part of the fingerprint, so a folder of
# an older version is prepared again. 2: test.h5's ``test_set`` attribute and the
# ``# test_set: <fingerprint>`` first line of test_poses.csv
PREP_VERSION = 2
ARRAY_FIELDS = [name for name, (dtype, _) in FIELDS.items() if dtype is not None]

log = get_logger(__name__)


@dataclass(frozen=True)
class Task:
    """One unit of work: a raw frame that gives zero or more pairs of one split."""

    task_id: str  # unique, file-name safe, e.g. "09-000123"
    split: str  # "train" or "test"
    payload: Mapping[str, Any] = field(default_factory=dict)


@dataclass
class PrepResult:
    out: Path
    counts: dict[str, int]
    skipped: list[dict[str, str]]
    finished: bool  # False for a shard run that left tasks to other shards
    seconds: float
    # wall seconds of the stages of this run: "process" (the frames it ran, in the pool) and
    # "assemble" (writing the pair files from the staged frames)
    timings: dict[str, float] = field(default_factory=dict)
    processed: int = 0  # frames processed by this run (not taken from an earlier one)

    @property
    def outputs(self) -> dict[str, Path]:
        return {s: self.out / f"{s}.h5" for s in self.counts}


class Filtered(Exception):
    """Raised by a task whose frame a protocol filter drops (not an error: it is counted in
    the manifest under ``filtered`` by reason, e.g. ``fewer than 45000 points``)."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(reason)


class SkippedFramesError(Corri2pError):
    """Some frames were skipped (and ``allow_skips`` was not given); the rest is written."""

    def __init__(self, skipped: list[dict[str, str]], out: Path):
        self.skipped = skipped
        super().__init__(
            f"{len(skipped)} frame(s) skipped (listed above and in {out / 'manifest.json'}); "
            "the rest is written. Pass --allow-skips to accept this."
        )


def _safe_id(task_id: str) -> str:
    """A file name for a task id: the id with unsafe characters replaced, plus a short hash of
    the id itself, so that ids such as ``a/b`` and ``a_b`` never share a staging file."""
    name = "".join(c if c.isalnum() or c in "-." else "_" for c in task_id)
    return f"{name}-{hashlib.blake2b(task_id.encode(), digest_size=4).hexdigest()}"


def _atomic_write_bytes(path: Path, write: Callable[[Any], None]) -> None:
    atomic_write(path, write)  # a refused write: WriteError naming the file, no temp file left


def _stage_result(staging: Path, task: Task, pairs: list[dict[str, Any]]) -> None:
    arrays: dict[str, np.ndarray] = {}
    if pairs:
        for name in ARRAY_FIELDS:
            arrays[name] = np.stack([np.asarray(p[name], dtype=FIELDS[name][0]) for p in pairs])
    arrays["pair_id"] = np.array([p["pair_id"] for p in pairs], dtype=str)
    arrays["source"] = np.array(
        [p["source"] if isinstance(p.get("source"), str) else json.dumps(p.get("source", {}),
                                                                          sort_keys=True)
         for p in pairs], dtype=str)
    buf = io.BytesIO()  # the archive in memory first: a refused write is one clean error
    np.savez(buf, **arrays)
    data = buf.getvalue()
    _atomic_write_bytes(staging / f"{_safe_id(task.task_id)}.npz", lambda fh: fh.write(data))


def _file_stat(path: str) -> list[int] | None:
    """``[size, mtime_ns]`` of a file, None if absent: what tells a fixed input from the same
    bad one (``retry_skips``)."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns]


def _stage_skip(staging: Path, task: Task, path: str, reason: str) -> None:
    text = json.dumps({"task": task.task_id, "file": path, "reason": reason,
                       "stat": _file_stat(path)}).encode()
    _atomic_write_bytes(staging / f"{_safe_id(task.task_id)}.skip.json", lambda fh: fh.write(text))


def _run_one(process: Callable, task: Task, params: Mapping[str, Any], staging: str) -> tuple:
    """Worker body: process one task and stage its result. Bad input (an ``InputError``) is
    staged as a skip; any other exception is a bug and propagates, stopping the run."""
    staging_path = Path(staging)
    try:
        pairs = process(task, params)
    except Filtered as e:
        text = json.dumps({"task": task.task_id, "reason": e.reason}).encode()
        _atomic_write_bytes(staging_path / f"{_safe_id(task.task_id)}.filtered.json",
                            lambda fh: fh.write(text))
        return task.task_id, 0, None
    except InputError as e:
        _stage_skip(staging_path, task, e.path, e.problem)
        return task.task_id, 0, (e.path, e.problem)
    _stage_result(staging_path, task, pairs)
    return task.task_id, len(pairs), None


def _init_worker(parent: int | None = None) -> None:
    """One thread per worker process: OpenMP and BLAS via the environment (set before the
    spawn), OpenCV's own pool here. On Linux the worker also asks the kernel for SIGTERM when
    its parent dies, so a killed prep (even ``kill -9``) leaves no worker running."""
    import cv2

    cv2.setNumThreads(1)
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM))
        if parent is not None and os.getppid() != parent:  # it died before the line above
            os._exit(1)


@contextmanager
def one_thread_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    """A spawn process pool whose workers run one OpenMP / BLAS / OpenCV thread each (the
    thread variables are set for the spawn and restored after)."""
    keys = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update({k: "1" for k in keys})
    try:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                                 initializer=_init_worker, initargs=(os.getpid(),)) as pool:
            yield pool
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


STAGED = (".npz", ".skip.json", ".filtered.json")


def _is_staged(staging: Path, task: Task) -> bool:
    sid = _safe_id(task.task_id)
    return any((staging / f"{sid}{ext}").exists() for ext in STAGED)


def _drop_unreadable_staging(staging: Path) -> list[Path]:
    """Remove staged results that do not open (a torn file: its zip directory or JSON is
    cut): their frames are redone. Cheap (no data is read); a staged array that opens but does
    not read back is caught when the files are assembled. Returns the removed files."""
    import zipfile

    bad = []
    for f in sorted(staging.iterdir()):
        try:
            if f.name.endswith(".npz"):
                with zipfile.ZipFile(f):
                    pass
            elif f.name.endswith(".json") and f.name != "params.json":
                json.loads(f.read_text())
        except (OSError, ValueError, zipfile.BadZipFile):
            f.unlink(missing_ok=True)
            bad.append(f)
    return bad


def params_fingerprint(params: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()


QUICK_BYTES = 1 << 20


def quick_hash(path: Path) -> str:
    """sha256 of a file's size, first MiB and last MiB: a cheap check of a large file that a
    truncation, an append or an edit near either end changes."""
    size = path.stat().st_size
    h = hashlib.sha256(str(size).encode())
    with open(path, "rb") as fh:
        h.update(fh.read(QUICK_BYTES))
        if size > QUICK_BYTES:
            fh.seek(max(size - QUICK_BYTES, QUICK_BYTES))
            h.update(fh.read(QUICK_BYTES))
    return h.hexdigest()


# files checked by their full sha256 on every reuse (they decide the scores, and are small);
# the rest (train.h5) by size and quick_hash, and fully with verify="full"
ALWAYS_FULL = ("test.h5", "test_poses.csv")


def verify_outputs(out: Path, manifest: Mapping[str, Any], full: bool = False,
                   only: Sequence[str] | None = None) -> None:
    """Check the files a manifest lists (``only`` those named, when given) against the
    folder: presence, size, and the sha256 (test files always; every file with ``full``) or
    the quick hash. Raises :class:`~corri2p.errors.Corri2pError` naming the first file that
    does not match."""
    sums = manifest.get("checksums", {})
    sizes = manifest.get("sizes", {})
    quick = manifest.get("quick_checksums", {})
    for name in sorted(set(sums) | {f"{s}.h5" for s, n in manifest.get("counts", {}).items()
                                    if n}):
        if only is not None and name not in only:
            continue
        path = out / name
        if not path.is_file():
            raise Corri2pError(f"{path}: missing from the prepared folder (listed in its "
                               "manifest.json); pass --overwrite to prepare it again")
        if name in sizes and path.stat().st_size != sizes[name]:
            raise Corri2pError(f"{path}: {path.stat().st_size} bytes, the manifest says "
                               f"{sizes[name]} (truncated or replaced); pass --overwrite")
        if full or name in ALWAYS_FULL or name not in quick:
            ok = sha256_file(path) == sums.get(name)
        else:
            ok = quick_hash(path) == quick[name]
        if not ok:
            raise Corri2pError(f"{path}: its checksum differs from the manifest's (the file was "
                               "changed after it was written); pass --overwrite to prepare it "
                               "again")


def _older_scheme(old: Mapping[str, Any], params: Mapping[str, Any],
                  tasks_digest: str | None = None) -> bool:
    """The folder's manifest ``old`` says it was prepared with these parameters by an older
    corri2p: one whose fingerprint did not cover the task list and format version yet (no
    ``tasks_digest``), or one of the same tasks but another pair format or
    :data:`PREP_VERSION`."""
    return old.get("params") == json.loads(json.dumps(params, default=str)) and (
        "tasks_digest" not in old or old["tasks_digest"] == tasks_digest)


def _check_output_folder(out: Path, fingerprint: str, overwrite: bool, verify: str = "quick",
                         retry_skips: bool = False, params: Mapping[str, Any] | None = None,
                         tasks_digest: str | None = None) -> bool:
    """Return True if ``out`` already holds the finished, verified result of exactly this work
    (with ``retry_skips``, also one that skipped no frame)."""
    if out.exists() and not out.is_dir():
        raise Corri2pError(f"{out}: --out is a file, not a folder")
    manifest = out / "manifest.json"
    staging_params = out / STAGING / "params.json"
    existing, done = None, None  # the fingerprint found, the manifest (read once)
    if manifest.exists():
        try:
            done = json.loads(manifest.read_text())
            existing = done.get("fingerprint")
        except json.JSONDecodeError:
            existing = "unreadable"
    elif staging_params.exists():
        try:
            existing = json.loads(staging_params.read_text()).get("fingerprint")
        except json.JSONDecodeError:
            existing = "unreadable"
    elif out.exists() and any(out.glob("*.h5")):
        existing = "unknown"
    if existing == fingerprint and done is not None:
        changed = [s for s in done.get("skipped", []) if _file_stat(s["file"]) != s.get("stat")]
        try:
            verify_outputs(out, done, full=verify == "full")
        except Corri2pError:
            if not overwrite:
                raise
            log.info("%s: the prepared files do not match their manifest; preparing again", out)
        else:
            if not (retry_skips and changed):
                return True
            log.info("%s: the input of %d skipped frame(s) changed (%s); preparing again to "
                     "retry them", out, len(changed), changed[0]["file"])
        _clear_outputs(out)
        return False
    if existing is None or existing == fingerprint:
        return False
    older = done is not None and _older_scheme(done, params or {}, tasks_digest)
    if overwrite:
        log.info("%s: holds prepared data of other parameters or inputs; replacing it", out)
    else:
        raise Corri2pError(
            f"{out}: prepared by an older corri2p (its fingerprint or pair format changed); "
            "pass --overwrite to prepare it again" if older else
            f"{out}: holds prepared data of different parameters or inputs; "
            "pass --overwrite to replace it, or choose another --out"
        )
    _clear_outputs(out)
    return False


def _clear_outputs(out: Path) -> None:
    if not os.access(out, os.W_OK | os.X_OK):  # a finished read-only folder is still reusable
        raise Corri2pError(f"{out}: cannot write the output folder (permission denied)")
    for name in ("train.h5", "test.h5", "test_poses.csv", "manifest.json"):
        (out / name).unlink(missing_ok=True)
    shutil.rmtree(out / STAGING, ignore_errors=True)


def _execute(
    process: Callable,
    tasks: Sequence[Task],
    params: Mapping[str, Any],
    staging: Path,
    workers: int,
    desc: str,
) -> list[tuple]:
    results = []
    bar = tqdm(total=len(tasks), desc=desc, unit="frame", dynamic_ncols=True,
               disable=None, file=sys.stderr)
    t0 = time.perf_counter()

    def done(res: tuple) -> None:
        results.append(res)
        bar.update(1)
        bar.set_postfix(fps=f"{len(results) / max(time.perf_counter() - t0, 1e-9):.1f}",
                        skipped=sum(r[2] is not None for r in results))

    if workers <= 0:
        for task in tasks:
            done(_run_one(process, task, params, str(staging)))
    else:
        # spawn: open3d / OpenMP state must not be forked; one thread per worker process
        with one_thread_pool(workers) as pool:
            pending = set()
            queue = list(tasks)
            while queue or pending:
                while queue and len(pending) < 2 * workers:
                    pending.add(pool.submit(_run_one, process, queue.pop(0), params,
                                            str(staging)))
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    done(fut.result())
    bar.close()
    if tasks:
        log.info("%s: %d frames processed in %.1f s (%d skipped)", desc, len(results),
                 time.perf_counter() - t0, sum(r[2] is not None for r in results))
    return results


def _load_staged(f: Path, task: Task, redo: Callable[[Task], None]) -> Any:
    """The staged arrays of a task (read in full); a file that does not read back (edited) is
    removed and its frame redone here."""
    import zipfile

    for attempt in range(2):
        try:
            with np.load(f) as z:
                return {name: z[name] for name in z.files}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError):
            if attempt:
                raise
            log.info("%s: a staged result that does not read back; its frame is redone", f)
            f.unlink(missing_ok=True)
            redo(task)
            if not f.exists():  # the redone frame was skipped or filtered this time
                return {"pair_id": []}
    raise AssertionError("unreachable")


def _assemble(out: Path, staging: Path, tasks: Sequence[Task], attrs: Mapping[str, Any],
              crop_hw: Mapping[str, Sequence[int]], compression: str | None,
              redo: Callable[[Task], None]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for split in sorted({t.split for t in tasks}):
        writers: list[PairWriter] = []
        ids: list[str] = []
        poses: list[np.ndarray] = []  # of the test split: its test_set fingerprint
        try:
            counts[split] = _assemble_split(out, staging, tasks, split, attrs, crop_hw,
                                            compression, redo, ids, poses, writers)
            for writer in writers:
                if split == "test":
                    writer.attrs["test_set"] = test_set_digest(ids, np.asarray(poses))
                writer.close()
        except BaseException:
            for w in writers:  # nothing half-written stays behind (a WriteError aborted it)
                if w.tmp_path.exists():
                    w.abort()
            raise
    return counts


def _assemble_split(out: Path, staging: Path, tasks: Sequence[Task], split: str,
                    attrs: Mapping[str, Any], crop_hw: Mapping[str, Sequence[int]],
                    compression: str | None, redo: Callable[[Task], None], ids: list[str],
                    poses: list[np.ndarray], writers: list[PairWriter]) -> int:
    """Append the staged pairs of ``split``, in task order, to a new writer (put in
    ``writers`` as soon as it exists, so the caller can abort it); return how many (the test
    split's ids and poses are collected into ``ids`` and ``poses``)."""
    writer: PairWriter | None = None
    n = 0
    for task in tasks:
        if task.split != split:
            continue
        f = staging / f"{_safe_id(task.task_id)}.npz"
        if not f.exists():
            continue
        z = _load_staged(f, task, redo)
        if len(z["pair_id"]) == 0:
            continue
        if writer is None:
            writer = PairWriter(
                out / f"{split}.h5", z["image"].shape[1:3], z["points"].shape[1],
                {**attrs, "split": split, "crop_hw": list(crop_hw[split])},
                compression,
            )
            writers.append(writer)
        for i in range(len(z["pair_id"])):
            writer.append({name: z[name][i] for name in ARRAY_FIELDS}
                          | {"pair_id": str(z["pair_id"][i]), "source": str(z["source"][i])})
            if split == "test":
                ids.append(str(z["pair_id"][i]))
                poses.append(z["T_cam_pc"][i])
            n += 1
    return n


def write_test_poses(out: Path) -> Path | None:
    path = out / "test.h5"
    if not path.exists():
        return None
    from .pairs import PairFile

    with PairFile(path) as f:
        ids = f.pair_ids
        T = f.field("T_cam_pc")[:]
        derivation = f.field("T_cam_pc").file.attrs.get("derivation")  # a derived test set
    if isinstance(derivation, bytes):
        derivation = derivation.decode()
    csv_path = out / "test_poses.csv"
    text = io.StringIO(newline="")
    text.write(f"# test_set: {test_set_digest(ids, T, derivation)}\n")  # readers: comment="#"
    w = csv.writer(text)
    w.writerow(["pair_id"] + [f"T_cam_pc_{r}{c}" for r in range(4) for c in range(4)])
    for pid, M in zip(ids, T):
        w.writerow([pid] + [repr(float(x)) for x in M.reshape(-1)])
    return atomic_text(csv_path, text.getvalue())


def run_prep(
    process: Callable[[Task, Mapping[str, Any]], list[dict[str, Any]]],
    tasks: Sequence[Task],
    out: str | Path,
    params: Mapping[str, Any],
    attrs: Mapping[str, Any],
    crop_hw: Mapping[str, Sequence[int]],
    inputs: Mapping[str, Any],
    workers: int | None = None,
    num_shards: int = 1,
    shard_index: int = 0,
    overwrite: bool = False,
    allow_skips: bool = False,
    compression: str | None = None,
    desc: str = "prep",
    verify: str = "quick",
    retry_skips: bool = False,
) -> PrepResult:
    """Run a prep step resumably; see the module docstring.

    Args:
        process: top-level (picklable) function turning a task into pair dicts.
        tasks: every task of the job, in output order.
        out: output folder.
        params: everything the result depends on (preset, seed, inputs); its fingerprint
            guards the folder against mixing different work.
        attrs: pair-file attributes (dataset, preset, seed, ...).
        crop_hw: per split, the crop the Dataset applies to stored images.
        inputs: a description of the inputs for the manifest.
        workers: processes (0 runs in this process; None: one per CPU core).
        num_shards, shard_index: run only tasks ``i`` with ``i % num_shards == shard_index``;
            a later run with ``num_shards=1`` (the merge) finishes what is left and assembles.
        allow_skips: do not raise :class:`SkippedFramesError` when frames were skipped.
        verify: how a finished folder is checked before reuse: ``quick`` (sizes, full sha256
            of the test files, a quick hash of the rest) or ``full`` (every sha256).
        retry_skips: prepare a finished folder again if it skipped frames (the harness's
            choice: a frame skipped for a bad input is retried once the input is fixed).
    Returns:
        A :class:`PrepResult`.
    """
    t0 = time.perf_counter()
    out = Path(out)
    if not 0 <= shard_index < num_shards:
        raise Corri2pError(f"--shard-index must be in [0, {num_shards}), got {shard_index}")
    ids = [t.task_id for t in tasks]
    if len(set(ids)) != len(ids):
        raise Corri2pError("duplicate task ids")
    # what shapes the output: the parameters, every task (so another sequence list is other
    # work), the pair format and what else a prepared folder holds (PREP_VERSION)
    tasks_digest = hashlib.sha256(json.dumps([[t.task_id, t.split] for t in tasks]).encode()
                                  ).hexdigest()
    fingerprint = params_fingerprint({"params": params, "format_version": FORMAT_VERSION,
                                      "prep_version": PREP_VERSION, "tasks": tasks_digest})
    if verify not in ("quick", "full"):
        raise Corri2pError(f"verify must be 'quick' or 'full', not {verify!r}")

    def reuse() -> PrepResult | None:
        """The result of a folder that already holds exactly this work, else None."""
        if not _check_output_folder(out, fingerprint, overwrite, verify, retry_skips, params,
                                    tasks_digest):
            return None
        manifest = json.loads((out / "manifest.json").read_text())
        log.info("%s: already prepared with these parameters (%s); nothing to do", out,
                 manifest["counts"])
        result = PrepResult(out, manifest["counts"], manifest["skipped"], True,
                            time.perf_counter() - t0)
        if result.skipped and not allow_skips:
            raise SkippedFramesError(result.skipped, out)
        return result

    if not writable(out):  # a finished read-only folder is still reusable (no lock to take)
        done = reuse()
        if done is not None:
            return done
        raise Corri2pError(f"{out}: cannot write the output folder (permission denied)")
    job = _Job(process, tasks, out, params, attrs, crop_hw, inputs, workers, num_shards,
               shard_index, compression, desc, fingerprint, tasks_digest, t0)
    # one writer at a time (corri2p.locks): the whole job holds the folder's lock and every
    # shard lock; a shard of an array job holds its own shard lock while it works and the
    # folder's only to set up and to assemble, so shards run side by side. No process waits
    # for a lock while it holds the folder's (the whole job waits for a running shard with
    # nothing held), so none waits on another that waits on it.
    if num_shards == 1:
        return _whole_job(job, reuse, allow_skips)
    return _shard(job, reuse, allow_skips, overwrite)


SHARD_LOCKS = ".corri2p.shard-*.lock"


def _whole_job(job: _Job, reuse: Callable[[], PrepResult | None], allow_skips: bool
               ) -> PrepResult:
    """The whole prep under the folder's lock and every shard's (waiting, with nothing held,
    for a shard that is running)."""
    out = job.out
    while True:
        with ExitStack() as hold:
            hold.enter_context(folder_lock(out, "preparing it"))
            busy = None
            for other in sorted(out.glob(SHARD_LOCKS)):
                lock = try_lock(out, other.name)
                if lock is None:
                    busy = other.name
                    break
                hold.callback(lock.release)
            if busy is None:
                done = reuse()
                if done is not None:
                    return done
                _open_staging(out, job.fingerprint, job.params)
                timings = _process(job, _todo(job))
                return _finish(job, timings, allow_skips)
        log.warning("%s: a shard of an array job is running (%s); waiting for it", out, busy)
        with folder_lock(out, f"running after {busy}", name=busy):
            pass


def _shard(job: _Job, reuse: Callable[[], PrepResult | None], allow_skips: bool,
           overwrite: bool) -> PrepResult:
    """One shard: its own lock while it works (an identical shard waits for it, holding
    nothing), the folder's to set up and, once every shard is staged, to assemble."""
    out, mine = job.out, f".corri2p.shard-{job.shard_index}of{job.num_shards}.lock"
    with folder_lock(out, f"shard {job.shard_index + 1}/{job.num_shards}", name=mine):
        with folder_lock(out, "preparing it"):
            if overwrite:  # --overwrite clears the folder: not under a running shard
                for other in sorted(out.glob(SHARD_LOCKS)):
                    if other.name == mine:
                        continue
                    lock = try_lock(out, other.name)
                    if lock is None:
                        raise Corri2pError(f"{out}: another shard is running ({other.name}); "
                                           "--overwrite would clear its work: rerun once it "
                                           "has finished")
                    lock.release()
            done = reuse()
            if done is not None:
                return done
            _open_staging(out, job.fingerprint, job.params)
            todo = _todo(job)  # (under the folder's lock: no shard assembles meanwhile)
        timings = _process(job, todo)
    with folder_lock(out, "assembling it"):
        done = reuse()  # another shard assembled it meanwhile
        if done is not None:
            return done
        return _finish(job, timings, allow_skips)


@dataclass
class _Job:
    """What :func:`run_prep` was asked to do (its arguments and fingerprints)."""

    process: Callable[[Task, Mapping[str, Any]], list[dict[str, Any]]]
    tasks: Sequence[Task]
    out: Path
    params: Mapping[str, Any]
    attrs: Mapping[str, Any]
    crop_hw: Mapping[str, Sequence[int]]
    inputs: Mapping[str, Any]
    workers: int | None
    num_shards: int
    shard_index: int
    compression: str | None
    desc: str
    fingerprint: str
    tasks_digest: str
    t0: float


def _open_staging(out: Path, fingerprint: str, params: Mapping[str, Any]) -> Path:
    """The staging folder, made ready: writable, its parameters recorded, the temp files of
    dead processes and torn staged results removed."""
    staging = out / STAGING
    try:
        staging.mkdir(parents=True, exist_ok=True)
        probe = staging / f".write-test{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise Corri2pError(f"{out}: cannot write the output folder ({e.strerror})") from None
    params_text = json.dumps({"fingerprint": fingerprint, "params": params}, default=str)
    _atomic_write_bytes(staging / "params.json", lambda fh: fh.write(params_text.encode()))
    for stale in staging.glob("*.tmp*"):  # temp files of dead processes (not another shard's)
        pid = stale.name.rsplit(".tmp", 1)[1]
        if not (pid.isdigit() and Path(f"/proc/{pid}").exists()):
            stale.unlink(missing_ok=True)
    for bad in _drop_unreadable_staging(staging):
        log.info("%s: a staged result that does not read back; its frame is redone", bad)
    return staging


def _todo(job: _Job) -> list[Task]:
    """The tasks of this shard not staged yet."""
    staging = job.out / STAGING
    mine = [t for i, t in enumerate(job.tasks) if i % job.num_shards == job.shard_index]
    todo = [t for t in mine if not _is_staged(staging, t)]
    if len(todo) < len(mine):
        log.info("resuming: %d of %d frames already done", len(mine) - len(todo), len(mine))
    return todo


def _process(job: _Job, todo: list[Task]) -> dict[str, float]:
    """Stage the tasks ``todo``; the timings (with how many it did)."""
    staging = job.out / STAGING
    workers = job.workers
    if workers is None:
        workers = os.cpu_count() or 1
    shard_desc = job.desc if job.num_shards == 1 else \
        f"{job.desc} [shard {job.shard_index + 1}/{job.num_shards}]"
    t_process = time.perf_counter()
    _execute(job.process, todo, job.params, staging, workers, shard_desc)
    return {"process": time.perf_counter() - t_process, "done": len(todo)}


def _finish(job: _Job, timings: dict[str, float], allow_skips: bool) -> PrepResult:
    """Assemble the pair files, ``test_poses.csv`` and the manifest once every task of every
    shard is staged (else the unfinished result of a shard), and remove the staging folder."""
    out, tasks, t0 = job.out, job.tasks, job.t0
    staging = out / STAGING
    missing = [t for t in tasks if not _is_staged(staging, t)]
    skipped = []
    for f in sorted(staging.glob("*.skip.json")):
        skipped.append(json.loads(f.read_text()))
    if missing:
        log.info("shard %d/%d done; %d frames belong to other shards. Run without --num-shards "
                 "once all shards finished to merge.", job.shard_index + 1, job.num_shards,
                 len(missing))
        return PrepResult(out, {}, skipped, False, time.perf_counter() - t0)

    filtered: dict[str, int] = {}
    for f in sorted(staging.glob("*.filtered.json")):
        reason = json.loads(f.read_text())["reason"]
        filtered[reason] = filtered.get(reason, 0) + 1
    t_assemble = time.perf_counter()
    counts = _assemble(out, staging, tasks, job.attrs, job.crop_hw, job.compression,
                       redo=lambda task: _run_one(job.process, task, job.params, str(staging)))
    poses = write_test_poses(out)
    timings["assemble"] = time.perf_counter() - t_assemble
    outputs = [out / f"{s}.h5" for s in counts if (out / f"{s}.h5").exists()]
    if poses is not None:
        outputs.append(poses)
    manifest = {
        "tool_version": f"corri2p {__version__}",
        "fingerprint": job.fingerprint,
        "params": job.params,
        "format_version": FORMAT_VERSION,
        "prep_version": PREP_VERSION,
        "tasks_digest": job.tasks_digest,
        "inputs": job.inputs,
        "counts": counts,
        "num_frames": len(tasks),
        "skipped": skipped,
        "filtered": filtered,
        "checksums": {p.name: sha256_file(p) for p in outputs},
        "sizes": {p.name: p.stat().st_size for p in outputs},
        "quick_checksums": {p.name: quick_hash(p) for p in outputs},
    }
    atomic_text(out / "manifest.json", json.dumps(manifest, indent=2, default=str))
    shutil.rmtree(staging, ignore_errors=True)
    for s in skipped:
        log.info("skipped: %s: %s", s["file"], s["reason"])
    if not any(counts.values()):
        raise Corri2pError(f"{out}: no pair was kept (filtered: {filtered or 'none'}; "
                           f"skipped: {len(skipped)}); see {out / 'manifest.json'}")
    n_todo = int(timings.pop("done", 0))
    result = PrepResult(out, counts, skipped, True, time.perf_counter() - t0, timings, n_todo)
    if skipped and not allow_skips:
        raise SkippedFramesError(skipped, out)
    return result


def run_preset_prep(
    process: Callable[[Task, Mapping[str, Any]], list[dict[str, Any]]],
    tasks: Sequence[Task],
    out: str | Path,
    conf: Any,
    *,
    seed: int,
    root: Path,
    dataset_name: str,
    inputs: Mapping[str, Any],
    extra_params: Mapping[str, Any] | None = None,
    **run_options: Any,
) -> PrepResult:
    """:func:`run_prep` for a prep preset ``conf``: the parameters every task receives are the
    preset's plus ``seed`` (and ``extra_params``); the pair files carry the preset's name and
    parameters. ``run_options``: workers, num_shards, shard_index, overwrite, allow_skips,
    verify, retry_skips. An output folder inside the raw root is refused (it would write into
    the raw tree)."""
    from ..conf import conf_to_dict
    from .presets import preset_name

    root_r, out_r = Path(root).resolve(), Path(out).resolve()
    if out_r == root_r or root_r in out_r.parents:
        raise Corri2pError(f"{out}: --out lies inside the raw data root {root}; choose a folder "
                           "outside it")
    preset = conf_to_dict(conf)
    name = preset_name(conf)
    params = {**preset, **(extra_params or {}), "seed": int(seed), "preset": name,
              "source_root": str(root)}
    attrs = {"dataset": dataset_name, "preset": name, "preset_params": preset,
             "seed": int(seed), "source_root": Path(root).name}
    return run_prep(process, tasks, out, params, attrs,
                    crop_hw={"train": conf.crop_hw, "test": conf.crop_hw}, inputs=inputs,
                    compression=conf.compression, desc=f"prep {dataset_name}", **run_options)
