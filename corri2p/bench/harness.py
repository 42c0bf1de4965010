"""The main job: prepare what is missing, train or reuse each network, predict with every
method on the same frozen test pairs (pass one), score the predictions (pass two), write the
leaderboards.

Caches, each keyed by a hash of everything it depends on, so a changed config never reuses a
stale result and an unchanged one is never recomputed:

- prepared data: ``data/prepared/<preset name>-s<seed>/`` (the prep's own manifest guards it,
  and its files are verified against it; a prep that skipped frames is retried, and the skips
  are stated in the leaderboards and ``run.json``);
- networks: ``outputs/<dataset>/<profile>/networks/<key>-<hash(train conf, data)>/``;
- predictions: ``outputs/<dataset>/<profile>/methods/<name>-<hash(method, network, test)>/``
  with ``predictions.h5`` and the resolved ``conf.yaml``.

A cached ``model.pt`` or ``predictions.h5`` is reused only if it matches the ``.sha256`` record
written beside it when it was made (:mod:`corri2p.filehash`); otherwise it is made again, and
the run says why.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from tqdm import tqdm

from .. import jsonio
from ..conf import conf_hash, conf_to_dict, save_conf
from ..errors import Corri2pError, InputError
from ..filehash import checksum_matches, record_checksum
from ..settings import leaderboards_dir, outputs_dir, prepared_dir, raw_dir

__all__ = ["BenchConf", "DATASETS", "run_benchmark", "prepare_dataset"]

DATASETS = ("synth-kitti", "synth-nuscenes", "kitti", "nuscenes")
PERTURBATION = "yaw U(-2π, 2π) about camera y; tx, tz U(-10, 10) m; ty = 0"


@dataclass
class BenchConf:
    methods: list[str] = field(default_factory=lambda: ["all"])
    dataset: str = "synth-kitti"
    profile: str = "cpu"
    data: str = ""  # a prepared folder (train.h5 / test.h5); default from dataset + profile
    raw: str = ""  # raw dataset root (kitti / nuscenes); synthetic data is generated if absent
    synth_size: str = "bench"  # size of generated synthetic raw data
    seed: int = 0
    workers: int = 2  # prep workers
    device: str = "cpu"
    threads: int = 1  # torch CPU threads for prediction (0: torch's default)
    jobs: int = 2  # networks trained / methods predicted at once, one process each
    overwrite: bool = False  # retrain networks and recompute predictions
    overwrite_eval: bool = False  # recompute predictions (and scores)
    max_test_pairs: int = 0  # 0: every test pair
    leaderboards: str = ""  # default leaderboards/<dataset>
    outputs: str = ""  # default outputs/
    net_overrides: dict[str, list[str]] = field(default_factory=dict)  # key -> [k=v, ...]
    method_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)  # name -> options


def _prep_preset(dataset: str, profile: str) -> str:
    base = "nuscenes" if "nuscenes" in dataset else "kitti"
    return base if profile == "paper" else f"{base}-cpu"


def prepare_dataset(conf: BenchConf) -> Path:
    """The prepared folder of the run: ``conf.data`` as given, or generated (synthetic raw
    data) and prepared with the profile's preset, each step only if absent."""
    if conf.data:
        data = Path(conf.data)
        if not (data / "test.h5").is_file():
            raise Corri2pError(f"{data}: no test.h5 (prepare it with prep/kitti.py or "
                               "prep/nuscenes.py, or leave --data out)")
        if (data / "manifest.json").is_file():  # made by our prep: its files must match
            from ..data.engine import verify_outputs

            try:
                verify_outputs(data, json.loads((data / "manifest.json").read_text()))
            except Corri2pError as e:
                raise Corri2pError(f"{e} (with prep/kitti.py or prep/nuscenes.py; --data "
                                   "folders are never replaced by the harness)") from None
        return data
    from ..data import kitti, nuscenes
    from ..data.presets import load_preset, preset_name

    preset = _prep_preset(conf.dataset, conf.profile)
    raw = Path(conf.raw) if conf.raw else raw_dir(conf.dataset)
    if conf.dataset.startswith("synth-") and not conf.raw and not _raw_present(raw):
        from ..synth import generate_kitti, generate_nuscenes

        gen = generate_nuscenes if conf.dataset == "synth-nuscenes" else generate_kitti
        gen(raw, size=conf.synth_size, seed=conf.seed, workers=conf.workers, overwrite=True)
    elif not raw.exists():
        raise Corri2pError(f"{raw}: no raw {conf.dataset} data; pass --raw ROOT")
    name = f"{preset_name(load_preset(preset))}-s{conf.seed}"
    out = prepared_dir(f"{conf.dataset}-{name}")
    prep = nuscenes.prepare if "nuscenes" in conf.dataset else kitti.prepare
    # the folder is the harness's own cache, named by preset and seed: when its fingerprint
    # (raw data, preset, tasks, format) or its files no longer match, it is prepared again
    prep(raw, out, preset=preset, seed=conf.seed, workers=conf.workers, allow_skips=True,
         retry_skips=True, overwrite=True, dataset_name=conf.dataset)
    return out


def skipped_frames(data: Path) -> list[dict[str, str]]:
    """The frames the prep of ``data`` skipped (file and reason), from its manifest."""
    manifest = data / "manifest.json"
    return json.loads(manifest.read_text()).get("skipped", []) if manifest.is_file() else []


def _reusable_model(run_dir: Path) -> bool:
    """A finished network run that can be reused: ``model.pt`` matches its checksum record (a
    run from before the records is adopted if it loads as a safe checkpoint). A damaged run is
    removed, so that it is trained again."""
    from ..train.checkpoint import load_checkpoint

    model = run_dir / "model.pt"
    if not model.is_file():
        return False
    ok = checksum_matches(model)
    if ok is None:
        try:
            ckpt = load_checkpoint(model)
            ok = "model" in ckpt and "model_conf" in ckpt
        except InputError:
            ok = False
        if ok:
            record_checksum(model)
    if not ok:
        print(f"{model}: does not match its checksum record, or is no safe checkpoint "
              "(damaged or replaced); training it again", file=sys.stderr)
        shutil.rmtree(run_dir)
    return ok


def _resumable(run_dir: Path) -> bool:
    """False for an unfinished run whose ``checkpoint.pt`` cannot be read safely (torn, or
    written by an older corri2p): it starts again instead of failing."""
    from ..train.checkpoint import load_checkpoint

    ckpt = run_dir / "checkpoint.pt"
    if not ckpt.is_file():
        return True
    try:
        load_checkpoint(ckpt)
        return True
    except InputError as e:
        print(f"{e}; training {run_dir.name} from the start", file=sys.stderr)
        return False


def _reusable_predictions(path: Path) -> bool:
    if not path.is_file():
        return False
    if checksum_matches(path):
        return True
    print(f"{path}: has no checksum record or does not match it; predicting again",
          file=sys.stderr)
    return False


def _relative(path: Path) -> str:
    """``path`` relative to the working directory when below it (for committed outputs)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _train_seconds(run_dir: Path) -> float | None:
    """Training wall time of a network run: the sum of ``epoch_s`` over its ``log.jsonl``
    (the time it took when trained, also when this invocation reused it)."""
    from ..train import read_log

    log = read_log(run_dir)
    return round(sum(rec.get("epoch_s", 0.0) for rec in log), 1) if log else None


def _raw_present(raw: Path) -> bool:
    return (raw / "synth.json").exists() and ((raw / "sequences").is_dir() or
                                              any(raw.glob("v1.0-*")))


def _data_fingerprint(data: Path) -> str:
    """What the caches depend on of the prepared data: the prep manifest's checksums, or (a
    folder made elsewhere) the files' sizes and modification times."""
    manifest = data / "manifest.json"
    if manifest.exists():
        sums = json.loads(manifest.read_text())["checksums"]
        return sums.get("train.h5", "") + sums.get("test.h5", "")
    stats = [(data / n).stat() for n in ("train.h5", "test.h5") if (data / n).exists()]
    return "-".join(f"{st.st_size}:{st.st_mtime_ns}" for st in stats)


@dataclass
class _Stage:
    kind: str  # train | predict
    name: str


def run_benchmark(conf: BenchConf) -> Path:
    """Run the whole job of ``conf``; return the leaderboards folder."""
    from ..eval.leaderboards import MethodResult, write_leaderboards, write_root_index
    from ..eval.predictions import read_predictions
    from ..eval.score import score_predictions
    from ..methods import NETWORKS, list_methods, network_train_conf, select

    if conf.dataset not in DATASETS:
        raise Corri2pError(f"unknown dataset {conf.dataset!r}; known: {', '.join(DATASETS)}")
    t0 = time.perf_counter()
    specs = select(list(conf.methods))
    unknown = sorted(set(conf.net_overrides) - set(NETWORKS))
    if unknown:
        raise Corri2pError(f"net.{unknown[0]}: unknown network; known: {', '.join(NETWORKS)}")
    unknown = sorted(set(conf.method_overrides) - {m.name for m in list_methods()})
    if unknown:
        raise Corri2pError(f"method.{unknown[0]}: unknown method (see --list-methods)")
    data = prepare_dataset(conf)
    skipped = skipped_frames(data)
    for s in skipped:
        print(f"skipped frame: {s['file']}: {s['reason']}", file=sys.stderr)
    test_file = data / "test.h5"
    out_root = (Path(conf.outputs) if conf.outputs else outputs_dir()) / conf.dataset / conf.profile
    fingerprint = _data_fingerprint(data)

    # resolve every cache key first, so the progress bar knows the work ahead; networks with
    # the same training identity (e.g. a density variant equal to CorrI2P) share one run
    keys = sorted({k for spec in specs for k in spec.networks}, key=list(NETWORKS).index)
    networks: dict[str, tuple[Any, Path]] = {}
    by_hash: dict[str, Path] = {}
    for net_key in keys:
        tconf = network_train_conf(net_key, conf.profile, str(data),
                                   conf.net_overrides.get(net_key, []))
        ident = {k: v for k, v in conf_to_dict(tconf).items()
                 if k not in ("out", "resume", "progress", "data", "num_workers", "threads")}
        key = conf_hash({"train": ident, "data": fingerprint})
        run_dir = by_hash.setdefault(key, out_root / "networks" / f"{net_key}-{key}")
        networks[net_key] = (tconf, run_dir)
    methods: dict[str, tuple[Any, Path]] = {}
    for spec in specs:
        options = {**spec.options, **conf.method_overrides.get(spec.name, {})}
        spec = type(spec)(**{**asdict(spec), "options": options})
        runs = sorted(networks[k][1].name for k in spec.networks)
        key = conf_hash({"method": asdict(spec), "networks": runs, "test": fingerprint,
                         "max_pairs": conf.max_test_pairs})
        methods[spec.name] = (spec, out_root / "methods" / f"{spec.name}-{key}")

    unique_runs = {d: k for k, (_, d) in reversed(list(networks.items()))}
    stages = [_Stage("train", k) for d, k in unique_runs.items()
              if conf.overwrite or not _reusable_model(d)]
    retrained = {networks[s.name][1] for s in stages}
    stages += [_Stage("predict", n) for n, (spec, d) in methods.items()
               if conf.overwrite or conf.overwrite_eval
               or any(networks[k][1] in retrained for k in spec.networks)
               or not _reusable_predictions(d / "predictions.h5")]
    bar = tqdm(total=len(stages) + len(methods) + 1, desc="benchmark", unit="stage",
               dynamic_ncols=True, file=sys.stderr, disable=None)

    train_jobs = []
    for stage in (s for s in stages if s.kind == "train"):
        tconf, run_dir = networks[stage.name]
        if conf.overwrite and run_dir.exists():
            shutil.rmtree(run_dir)
        elif not _resumable(run_dir):
            shutil.rmtree(run_dir)
        run_dir.parent.mkdir(parents=True, exist_ok=True)
        train_jobs.append((f"train {stage.name}", OmegaConf.merge(tconf, {
            "out": str(run_dir), "resume": run_dir.exists(), "device": conf.device,
            "progress": conf.jobs <= 1})))
    _run_jobs(_train_job, train_jobs, conf.jobs, bar)

    predict_jobs = []
    for stage in (s for s in stages if s.kind == "predict"):
        spec, mdir = methods[stage.name]
        mdir.mkdir(parents=True, exist_ok=True)
        runs = {k: networks[k][1] for k in spec.networks}
        save_conf({"method": asdict(spec),
                   "networks": {k: conf_to_dict(networks[k][0]) for k in spec.networks},
                   "network_runs": {k: str(v) for k, v in runs.items()},
                   "data": str(data), "test_fingerprint": fingerprint},
                  mdir / "conf.yaml")
        predict_jobs.append((f"predict {spec.name}", (spec, runs, test_file,
                                                       mdir / "predictions.h5", conf.device,
                                                       conf.max_test_pairs or None,
                                                       conf.threads)))
    _run_jobs(_predict_job, predict_jobs, conf.jobs, bar)

    results = []
    for name, (spec, mdir) in methods.items():
        bar.set_description(f"score {name}")
        pred_path = mdir / "predictions.h5"
        pred = read_predictions(pred_path)
        scores = score_predictions(pred, test_file)
        (mdir / "summary.json").write_text(jsonio.dumps(scores.summary, indent=2))
        results.append(MethodResult(spec, scores, pred.attrs, pred_path))
        bar.update(1)

    bar.set_description("leaderboards")
    from ..data.pairs import PairFile

    with PairFile(test_file) as f:
        attrs = f.attrs
    protocol = {
        "dataset": conf.dataset,
        "paper_key": "nuscenes" if "nuscenes" in conf.dataset else "kitti",
        "perturbation": PERTURBATION,
        "points": attrs.get("num_points"),
        "image": "x".join(str(x) for x in attrs.get("crop_hw", attrs.get("image_hw", []))),
        "profile": conf.profile,
        "skipped_frames": skipped,
    }
    lb = Path(conf.leaderboards) if conf.leaderboards else leaderboards_dir() / conf.dataset
    write_leaderboards(results, lb, protocol, test_file)
    # what differs from the profile, for the networks and methods this run used
    net_over = {k: v for k, v in conf.net_overrides.items() if k in networks}
    meth_over = {k: v for k, v in conf.method_overrides.items() if k in methods}
    if net_over or meth_over:
        lines = [f"- `net.{k}`: {', '.join(f'`{v}`' for v in vs)}"
                 for k, vs in sorted(net_over.items())]
        lines += [f"- `method.{k}`: {', '.join(f'`{o}={v}`' for o, v in opts.items())}"
                  for k, opts in sorted(meth_over.items())]
        with open(lb / "README.md", "a") as f:
            f.write(f"\n## Overrides of the `{conf.profile}` profile\n\n"
                    + "\n".join(lines) + "\n")
    if lb.resolve().parent == leaderboards_dir().resolve():  # a folder of the suite's index
        write_root_index(lb.parent)
    (lb / "run.json").write_text(jsonio.dumps({
        "methods": [r.spec.name for r in results], "profile": conf.profile,
        "data": _relative(data), "seconds": round(time.perf_counter() - t0, 1),
        "network_train_seconds": {k: _train_seconds(d) for k, (_, d) in networks.items()},
        "net_overrides": net_over, "method_overrides": meth_over,
        "skipped_frames": {"count": len(skipped), "frames": skipped},
    }, indent=2))
    bar.update(1)
    bar.close()
    return lb


def _train_job(tconf: Any) -> None:
    from .. import methods  # noqa: F401  (registers the zoo's trainer methods, e.g. deepi2p)
    from ..train import train

    train(tconf)


def _predict_job(args: tuple) -> None:
    from ..methods import predict

    spec, runs, test_file, out, device, max_pairs, threads = args
    if device == "cpu" and threads:
        torch.set_num_threads(threads)
    predict(spec, runs, test_file, out, device=device, max_pairs=max_pairs)


def _run_jobs(fn: Any, jobs: list[tuple[str, Any]], n_jobs: int, bar: tqdm) -> None:
    """Run ``fn(arg)`` for each (description, arg): in this process, or in ``n_jobs`` spawned
    processes (each keeps its own torch threads setting; a failure stops the run)."""
    if n_jobs <= 1 or len(jobs) <= 1:
        for desc, arg in jobs:
            bar.set_description(desc)
            fn(arg)
            bar.update(1)
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    with ProcessPoolExecutor(n_jobs, mp_context=mp.get_context("spawn")) as pool:
        pending = {pool.submit(fn, arg): desc for desc, arg in jobs}
        bar.set_description(", ".join(list(pending.values())[:n_jobs]))
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                pending.pop(fut)
                fut.result()  # re-raises the job's error here
                bar.update(1)
            if pending:
                bar.set_description(", ".join(list(pending.values())[:n_jobs]))


def parse_overrides(items: Sequence[str]) -> tuple[dict[str, list[str]], dict[str, dict]]:
    """``net.<key>.<dotted>=value`` and ``method.<name>.<option>=value`` overrides."""
    net: dict[str, list[str]] = {}
    meth: dict[str, dict[str, Any]] = {}
    for item in items:
        lhs, sep, value = item.partition("=")
        parts = lhs.split(".")
        if not sep or len(parts) < 3 or parts[0] not in ("net", "method"):
            raise Corri2pError(f"bad override {item!r}: use net.<network>.<key>=value or "
                               "method.<name>.<option>=value")
        if parts[0] == "net":
            net.setdefault(parts[1], []).append(f"{'.'.join(parts[2:])}={value}")
        else:
            meth.setdefault(parts[1], {})[".".join(parts[2:])] = OmegaConf.from_dotlist(
                [f"v={value}"]).v
    return net, meth
