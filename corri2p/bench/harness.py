"""The main job: check the whole config, prepare what is missing, train or reuse each network,
predict with every method on the same frozen test pairs (pass one), score the predictions
(pass two) and write the scored results into the leaderboard folder
(:mod:`corri2p.eval.results`), from which the reporting layer writes the tables.

Caches, each keyed by a hash of everything it depends on, so a changed config never reuses a
stale result and an unchanged one is never recomputed:

- prepared data: ``data/prepared/<preset name>-s<seed>/`` (the prep's own manifest guards it,
  and its files are verified against it; a prep that skipped frames is retried, and the skips
  are stated in the leaderboards and ``run.json``);
- networks: ``outputs/<dataset>/<profile>/networks/<name>-<hash(train conf, data, network
  code version)>/``, or the shipped network zoo's entry of the same key (``zoo/``,
  :mod:`corri2p.bench.netzoo`; ``networks=zoo``, the default) trained at the zoo's budget;
  a network without an entry that applies is trained here at the bench's budget, and the run
  says why the entry did not apply;
- predictions: ``outputs/<dataset>/<profile>/methods/<name>-<hash(method, network, test)>/``
  with ``predictions.h5`` and the resolved ``conf.yaml``.

A cached ``model.pt`` or ``predictions.h5`` is reused only if it matches the ``.sha256`` record
written beside it when it was made (:mod:`corri2p.filehash`); otherwise it is made again, and
the run says why.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from .. import jsonio
from ..conf import at_least, build_conf, check_bounds, conf_hash, conf_to_dict, save_conf
from ..errors import Corri2pError, InputError
from ..filehash import checksum_matches, record_checksum
from ..settings import leaderboards_dir, outputs_dir, prepared_dir, raw_dir
from ..train import PROFILES, train_identity
from .netzoo import (
    lookup,
    network_code_version,
    network_key,
    steps_of,
    zoo_layer,
    zoo_root,
    zoo_spec,
)

__all__ = ["BenchConf", "DATASETS", "build_bench_conf", "bench_preset_path", "plan_benchmark",
           "run_benchmark", "prepare_dataset"]

DATASETS = ("synth-kitti", "synth-nuscenes", "kitti", "nuscenes")
NETWORK_SOURCES = ("zoo", "train")
TIMING_MODES = ("keep", "update")


@dataclass
class BenchConf:
    """The benchmark config: these defaults, then a preset (``corri2p/configs/bench/<name>.yaml``
    or a YAML path), then ``key=value`` overrides (``benchmark/run.py``)."""

    methods: list[str] = field(default_factory=lambda: ["all"])  # names and groups
    # the evaluation protocols to run (docs/METHODS.md "Two protocols"); each method runs under
    # those of them its config lists (its `protocols`)
    protocols: list[str] = field(default_factory=lambda: ["corrected", "official"])
    dataset: str = "synth-kitti"  # synth-kitti | synth-nuscenes | kitti | nuscenes
    profile: str = "cpu"  # cpu | paper
    data: str = ""  # a prepared folder (train.h5 / test.h5); default from dataset + profile
    raw: str = ""  # raw dataset root (kitti / nuscenes); synthetic data is generated if absent
    synth_size: str = "bench"  # size of generated synthetic raw data: tiny | bench
    seed: int = 0
    workers: int = 2  # prep and generator worker processes
    device: str = "cpu"
    threads: int = 1  # torch CPU threads for prediction (0: torch's default)
    jobs: int = 2  # networks trained / methods predicted at once, one process each
    # where the networks come from: `zoo` (the shipped network zoo where an entry applies, else
    # trained here at the bench's budget) or `train` (all trained here at the bench's budget)
    networks: str = "zoo"
    zoo: str = ""  # the zoo folder (default: zoo/ of the suite's root)
    overwrite: bool = False  # retrain networks and recompute predictions (zoo entries stay)
    overwrite_eval: bool = False  # recompute predictions (and scores)
    max_test_pairs: int = 0  # 0: every test pair
    leaderboards: str = ""  # default leaderboards/<dataset>
    # the folder's rows of methods this run does not run: kept (false) or removed (true); a
    # run of some methods adds to a leaderboard, it never removes another method's row
    replace: bool = False
    # the timings of a row whose results did not change: `keep` the recorded ones (a rerun
    # rewrites no file) or `update` them with this run's
    timings: str = "keep"
    outputs: str = ""  # default outputs/
    method_dirs: list[str] = field(default_factory=list)  # folders of method configs
    # per network name (a method config's network.name): a layer over its training config
    net: dict[str, Any] = field(default_factory=dict)
    # per method name: a layer over its pipeline options
    method: dict[str, Any] = field(default_factory=dict)


# the numeric keys of BenchConf and the values they may take
BENCH_BOUNDS = {"seed": at_least(0), "workers": at_least(0), "threads": at_least(0),
                "jobs": at_least(1), "max_test_pairs": at_least(0)}


def bench_preset_path(name: str) -> Path:
    """A bench preset: ``corri2p/configs/bench/<name>.yaml``, or ``name`` itself when it is a
    YAML file."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise Corri2pError(f"{path}: no such bench preset file")
        return path
    here = Path(__file__).resolve().parents[1] / "configs" / "bench"
    path = here / f"{name}.yaml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in here.glob("*.yaml")))
        raise Corri2pError(f"unknown bench preset {name!r}; known: {known}")
    return path


def build_bench_conf(preset: str = "", overrides: Sequence[str] = (),
                     **values: Any) -> DictConfig:
    """The frozen bench config: :class:`BenchConf`, the preset, ``values`` (keyword
    arguments), then ``key=value`` overrides; an unknown key raises naming it and the valid
    ones."""
    layers = [bench_preset_path(preset) if preset else None, values or None]
    try:
        conf = build_conf(BenchConf, *layers, overrides=list(overrides), struct=False)
    except Corri2pError as e:
        msg = str(e).removeprefix("bad configuration: ")
        if msg.startswith("Key '"):  # an unknown key (omegaconf suggests a close one)
            msg += f"; valid keys: {', '.join(OmegaConf.structured(BenchConf))}"
        raise Corri2pError(f"bench: {msg}") from None
    check_bounds(conf, BENCH_BOUNDS, "bench: ")
    return conf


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


@dataclass
class _Plan:
    """The resolved run: the methods with their checked options."""

    methods: list[Any]
    options: dict[str, dict[str, Any]]


def plan_benchmark(conf: DictConfig) -> _Plan:
    """Resolve and check everything a run needs before any data is made or network trained:
    the methods, every ``net.<name>`` and ``method.<name>`` override, each method's options
    (and solver options) and each network's training config. A bad key fails here, in
    seconds, naming the key and the valid ones."""
    from ..methods import load_methods, network_train_conf, select

    if conf.dataset not in DATASETS:
        raise Corri2pError(f"dataset: unknown dataset {conf.dataset!r}; known: "
                           f"{', '.join(DATASETS)}")
    if conf.profile not in PROFILES:
        raise Corri2pError(f"profile: unknown profile {conf.profile!r}; known: "
                           f"{', '.join(PROFILES)}")
    from ..methods.family import PROTOCOLS

    bad = [p for p in conf.protocols if p not in PROTOCOLS]
    if bad or not conf.protocols:
        raise Corri2pError(f"protocols: unknown protocol {bad[0]!r}; known: "
                           f"{', '.join(PROTOCOLS)}" if bad else "protocols: empty")
    if conf.timings not in TIMING_MODES:
        raise Corri2pError(f"timings: {conf.timings!r} is not one of {', '.join(TIMING_MODES)}")
    if conf.networks not in NETWORK_SOURCES:
        raise Corri2pError(f"networks: {conf.networks!r} is not one of "
                           f"{', '.join(NETWORK_SOURCES)}")
    if len(set(conf.protocols)) != len(conf.protocols):
        raise Corri2pError(f"protocols: {list(conf.protocols)} names a protocol twice")
    every = load_methods(conf.method_dirs)
    chosen = select(list(conf.methods), every)
    specs = [m.under(p) for m in chosen for p in conf.protocols if p in m.conf.protocols]
    if not specs:
        raise Corri2pError(f"no selected method runs under protocols {list(conf.protocols)}")
    nets = {m.network_name(r) for m in every.values() for r in m.networks()}
    unknown = sorted(set(conf.net) - nets)
    if unknown:
        raise Corri2pError(f"net.{unknown[0]}: unknown network; known: {', '.join(sorted(nets))}")
    variants = {m.under(p).name for m in every.values() for p in m.conf.protocols}
    unknown = sorted(set(conf.method) - set(every) - variants)
    if unknown:
        raise Corri2pError(f"method.{unknown[0]}: unknown method; known: {', '.join(every)} "
                           f"(under a protocol: {', '.join(sorted(variants - set(every)))})")
    unused = sorted(set(conf.method) - {m.config_name for m in specs} - {m.name for m in specs})
    for name in unused:
        print(f"warning: method.{name}: no method of this run is {name} (its overrides are "
              "unused)", file=sys.stderr)
    options = {}
    for m in specs:
        options[m.name] = m.options(_method_layer(conf.method, m))
        for role in m.networks():
            network_train_conf(m, conf.profile, "", _layer(conf.net, m.network_name(role)), role)
    return _Plan(specs, options)


def _method_layer(section: Any, m: Any) -> dict[str, Any]:
    """``method.<name>`` overrides apply under every protocol, ``method.<name>@<protocol>``
    ones under that protocol only (on top)."""
    layer = _layer(section, m.config_name)
    if m.name != m.config_name:
        layer = conf_to_dict(OmegaConf.merge(layer, _layer(section, m.name)))
    return layer


def _layer(section: Any, name: str) -> dict[str, Any]:
    """The override layer of ``name`` in a ``net`` / ``method`` section ({} when none)."""
    value = section.get(name) if section else None
    if value is None:
        return {}
    if not isinstance(value, (dict, DictConfig)):
        raise Corri2pError(f"{name}: overrides must be keys (e.g. {name}.epochs=80), got "
                           f"{value!r}")
    return conf_to_dict(value)


def run_benchmark(conf: DictConfig | BenchConf) -> Path:
    """Run the whole job of ``conf`` (see module doc) and write its scored results into the
    leaderboard folder (``results.json``, ``per_pair/``, ``run.json``:
    :mod:`corri2p.eval.results`); return that folder. The tables, figures and pages are the
    reporting layer's (``corri2p.report.write_leaderboards``, which ``benchmark/run.py``
    calls)."""
    from ..eval.predictions import read_predictions, restrict, test_set_fingerprint
    from ..eval.results import (
        MACHINE_ATTRS,
        Entry,
        load_entries,
        merge_entries,
        protocol_of,
        read_run,
        save_entries,
        write_run,
    )
    from ..eval.score import score_predictions
    from ..methods import network_train_conf

    if not isinstance(conf, DictConfig):
        conf = build_bench_conf(**asdict(conf))
    t0 = time.perf_counter()
    plan = plan_benchmark(conf)
    data = prepare_dataset(conf)
    skipped = skipped_frames(data)
    for s in skipped:
        print(f"skipped frame: {s['file']}: {s['reason']}", file=sys.stderr)
    test_file = data / "test.h5"
    out_root = (Path(conf.outputs) if conf.outputs else outputs_dir()) / conf.dataset / conf.profile
    fingerprint = _data_fingerprint(data)
    lb = Path(conf.leaderboards) if conf.leaderboards else leaderboards_dir() / conf.dataset
    test_set = test_set_fingerprint(test_file)
    others, dropped = other_rows(lb, {m.name for m in plan.methods}, test_set, conf)

    # resolve every cache key first, so the progress bar knows the work ahead; networks with
    # the same training identity (e.g. a density variant equal to CorrI2P) share one run
    networks: dict[Path, tuple[Any, Any]] = {}  # run folder -> (train conf, method)
    roles: dict[str, dict[str, Path]] = {}  # method -> role -> run folder
    keys: dict[Path, str] = {}  # run folder -> its key
    from_zoo: set[Path] = set()  # run folders that are zoo entries
    labels: dict[Path, str] = {}  # run folder -> network@protocol
    zoo = NetworkSource(conf, fingerprint) if conf.networks == "zoo" else None
    for m in plan.methods:
        roles[m.name] = {}
        for role in m.networks():
            name = m.network_name(role)
            layer = _layer(conf.net, name)
            entry = zoo.entry(m, role, str(data), layer) if zoo else None
            if entry is not None:
                run_dir, tconf = entry
                from_zoo.add(run_dir)
                key = run_dir.name.rsplit("-", 1)[1]
            else:
                tconf = network_train_conf(m, conf.profile, str(data), layer, role)
                key = network_key(train_identity(tconf), fingerprint, network_code_version(m))
                run_dir = next((d for d in networks if keys[d] == key), None) or _run_folder(
                    out_root / "networks", name, key)
            networks.setdefault(run_dir, (tconf, m))
            keys[run_dir] = key
            roles[m.name][role] = run_dir
            labels.setdefault(run_dir, f"{name}@{m.protocol}")
    stages = [_Stage("train", str(d)) for d in networks if d not in from_zoo
              and (conf.overwrite or not _reusable_model(d))]
    retrained = {Path(s.name) for s in stages}
    if zoo is not None:
        for d in networks:
            if d not in from_zoo:
                zoo.tell(labels[d], d, d in retrained)
    methods: dict[str, tuple[Any, Path]] = {}
    reused_full: set[str] = set()  # methods scored on the first n pairs of a full run's file
    for m in plan.methods:
        what = {"family": m.family.name, "pipeline": m.pipeline,
                "options": plan.options[m.name], "code": _family_code(m),
                "networks": {r: keys[d] for r, d in roles[m.name].items()},
                "test": fingerprint}
        key = conf_hash({**what, "max_pairs": conf.max_test_pairs})
        mdir = out_root / "methods" / f"{m.name}-{key}"
        if conf.max_test_pairs and not (conf.overwrite or conf.overwrite_eval or any(
                r in retrained for r in roles[m.name].values())):
            # the predictions of every pair hold those of the first n: reuse them if made
            full = out_root / "methods" / f"{m.name}-{conf_hash({**what, 'max_pairs': 0})}"
            if checksum_matches(full / "predictions.h5"):
                mdir = full
                reused_full.add(m.name)
        methods[m.name] = (m, mdir)

    stages += [_Stage("predict", n) for n, (m, d) in methods.items()
               if conf.overwrite or conf.overwrite_eval
               or any(r in retrained for r in roles[n].values())
               or not _reusable_predictions(d / "predictions.h5")]
    bar = tqdm(total=len(stages) + len(methods) + 1, desc="benchmark", unit="stage",
               dynamic_ncols=True, file=sys.stderr, disable=None)

    check_contracts([m for m in plan.methods
                     if any(d in retrained for d in roles[m.name].values())],
                    {m.name: {r: networks[d][0] for r, d in roles[m.name].items()}
                     for m in plan.methods}, test_file, plan.options, conf.device)

    train_jobs = []
    for stage in (s for s in stages if s.kind == "train"):
        run_dir = Path(stage.name)
        tconf, m = networks[run_dir]
        if (conf.overwrite and run_dir.exists()) or not _resumable(run_dir):
            shutil.rmtree(run_dir)
        run_dir.parent.mkdir(parents=True, exist_ok=True)
        train_jobs.append((f"train {run_dir.name.rsplit('-', 1)[0]}", (m.ref(), OmegaConf.merge(
            tconf, {"out": str(run_dir), "resume": run_dir.exists(), "device": conf.device,
                    "progress": conf.jobs <= 1}))))
    _run_jobs(_train_job, train_jobs, conf.jobs, bar)

    to_predict: dict[str, tuple] = {}  # method -> what its job needs
    for stage in (s for s in stages if s.kind == "predict"):
        m, mdir = methods[stage.name]
        mdir.mkdir(parents=True, exist_ok=True)
        runs = roles[m.name]
        save_conf({"method": m.name, "config": conf_to_dict(m.conf), "path": str(m.path),
                   "options": plan.options[m.name],
                   "networks": {r: conf_to_dict(networks[d][0]) for r, d in runs.items()},
                   "network_runs": {r: str(d) for r, d in runs.items()},
                   "data": str(data), "test_fingerprint": fingerprint}, mdir / "conf.yaml")
        to_predict[m.name] = (str(m.path), m.protocol, plan.options[m.name],
                              {r: str(d) for r, d in runs.items()}, str(mdir / "predictions.h5"))
    seconds = _predict_seconds(lb / "results.json")
    predict_jobs, job_seconds = [], {}
    for names in share_groups({n: tuple(sorted(t[3].values())) for n, t in to_predict.items()},
                              seconds, conf.jobs):
        desc = names[0] + (f" (+{len(names) - 1} sharing its networks)" if len(names) > 1 else "")
        job_seconds[desc] = sum(seconds.get(n, math.inf) for n in names)
        predict_jobs.append((f"predict {desc}", ([to_predict[n] for n in names], str(test_file),
                                                 conf.device, conf.max_test_pairs or None,
                                                 conf.threads)))
    if conf.jobs > 1:  # longest first, so that no long job starts last and runs alone
        predict_jobs = longest_first(predict_jobs, job_seconds, "predict ")
    _run_jobs(_predict_job, predict_jobs, conf.jobs, bar)

    entries = []
    first_ids = _first_pair_ids(test_file, conf.max_test_pairs)
    for name, (m, mdir) in methods.items():
        bar.set_description(f"score {name}")
        pred_path = mdir / "predictions.h5"
        pred = read_predictions(pred_path)
        if name in reused_full:  # a full run's file: its first n pairs
            pred = restrict(pred, first_ids)
        scores = score_predictions(pred, test_file, conf.max_test_pairs or None)
        if name not in reused_full:  # (the full run's summary.json stays its own)
            (mdir / "summary.json").write_text(jsonio.dumps(scores.summary, indent=2))
        attrs = {k: v for k, v in pred.attrs.items()
                 if isinstance(v, (str, int, float, bool)) and k not in MACHINE_ATTRS}
        info = {"evaluation": m.protocol,
                "networks": {r: d.name for r, d in roles[name].items()},
                "network_source": {r: "zoo" if d in from_zoo else "trained here"
                                   for r, d in roles[name].items()},
                "train_steps": {r: _train_steps(networks[d][0], d, data)
                                for r, d in roles[name].items()},
                "train_seconds": {r: _train_seconds(d) for r, d in roles[name].items()},
                "config": _relative(m.path)}
        entries.append(Entry(name, m.label, "method", m.groups, test_set, scores, attrs,
                             _relative(pred_path), info))
        bar.update(1)

    bar.set_description("results")
    lb.mkdir(parents=True, exist_ok=True)
    old = load_entries(lb)
    entries = _kept_timings(entries, old, conf.timings)
    names = {e.name for e in entries}
    for e in old:
        if e.source == "submission" and e.name in names:
            print(f"{lb}: submission {e.name!r} is replaced by the method of that name this run "
                  "ran (its record stays in submissions.json)", file=sys.stderr)
    merged = merge_entries(old, entries, drop=set(dropped))
    save_entries(lb, merged)
    used = {m.network_name(r) for m in plan.methods for r in m.networks()}
    run = {
        "methods": [m.name for m in plan.methods], "profile": conf.profile,
        "protocols": list(conf.protocols),
        "max_test_pairs": int(conf.max_test_pairs),  # 0: every pair; else the first n
        "protocol": protocol_of(test_file, conf.dataset, conf.profile),
        "data": _relative(data), "test_file": _relative(test_file), "test_set": test_set,
        "network_train_seconds": {d.name: _train_seconds(d) for d in networks},
        "networks": conf.networks,
        "networks_from_zoo": sorted(_relative(d) for d in from_zoo),
        # what differs from the profile, for the networks and methods this run used
        "net_overrides": {k: v for k, v in conf_to_dict(conf.net).items() if k in used},
        "method_overrides": {k: v for k, v in conf_to_dict(conf.method).items()
                             if k in methods or k in {m.config_name for m in plan.methods}},
        "skipped_frames": {"count": len(skipped), "frames": skipped},
    }
    write_run(lb, merge_runs(read_run(lb), run, [e for e in merged if e.name in others]))
    seconds_taken = round(time.perf_counter() - t0, 1)
    _log_run(out_root, {"leaderboards": _relative(lb), "methods": run["methods"],
                        "seconds": seconds_taken, "test_set": test_set})
    print(f"benchmark: {len(entries)} rows in {seconds_taken} s"
          + (f"; kept {len(others)} other rows in {lb}" if others else ""),
          file=sys.stderr)
    bar.update(1)
    bar.close()
    return lb


def check_contracts(methods: list[Any], train_confs: dict[str, dict[str, Any]], test_file: Path,
                    options: dict[str, dict[str, Any]], device: str) -> None:
    """Before any network of ``methods`` trains: each one's contract on the first test pair
    with its networks untrained (:func:`corri2p.methods.predict.check_contract`), so that a
    pipeline that breaks the contract fails in seconds, not after the training."""
    from ..methods.predict import check_contract

    if not methods:
        return
    t0 = time.perf_counter()
    for m in methods:
        check_contract(m, train_confs[m.name], test_file, options[m.name], device)
    print(f"contract: {len(methods)} methods checked on one test pair before training "
          f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr)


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
            print(f"{lb}: replace=true: removing {len(drop)} rows this run does not give "
                  f"({', '.join(drop)})", file=sys.stderr)
        return [e.name for e in others if e.name not in drop], drop
    if why:
        shown = [e.name for e in others]
        raise Corri2pError(
            f"{lb}: holds {len(others)} other rows scored on {why} "
            f"({', '.join(shown[:4])}{', ...' if len(shown) > 4 else ''}); "
            "this run's rows cannot share their tables: write elsewhere (--leaderboards DIR), "
            "or pass replace=true to remove them")
    return [e.name for e in others], []


def merge_runs(prev: dict[str, Any], run: dict[str, Any], kept: list[Any]) -> dict[str, Any]:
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


def _kept_timings(entries: list[Any], old: list[Any], timings: str) -> list[Any]:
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
        print(f"timings: {kept} of {len(entries)} rows have the results already recorded; their "
              "recorded timings are kept (timings=update records this run's, which are in "
              "each method's summary.json under outputs/)", file=sys.stderr)
    return out


def _first_pair_ids(test_file: Path, n: int) -> list[str]:
    """The ids of the first ``n`` test pairs ([] for ``n`` 0: every pair)."""
    if not n:
        return []
    from ..data.pairs import PairFile

    with PairFile(test_file) as f:
        return list(f.pair_ids[:n])


def _log_run(out_root: Path, record: dict[str, Any]) -> None:
    """Append a run's record (date, seconds) to ``<outputs>/<dataset>/<profile>/runs.jsonl``."""
    import datetime as dt

    out_root.mkdir(parents=True, exist_ok=True)
    record = {"date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"), **record}
    with open(out_root / "runs.jsonl", "a") as f:
        f.write(jsonio.dumps(record) + "\n")


class NetworkSource:
    """The zoo's side of a run: for each network, the zoo entry that applies (its folder and
    the training config it was trained with), or None after saying once why none applies."""

    def __init__(self, conf: DictConfig, fingerprint: str):
        self.conf, self.fingerprint = conf, fingerprint
        self.root = zoo_root(conf.zoo)
        self.spec = zoo_spec(self.root)
        self.said: set[str] = set()
        self.why: dict[str, str] = {}  # network@protocol -> why its entry did not apply
        self.found: dict[tuple, tuple[Any, str]] = {}

    def entry(self, m: Any, role: str, data: str, layer: dict[str, Any]
              ) -> tuple[Path, Any] | None:
        name = m.network_name(role)
        tconf = zoo_train_conf(self.spec, self.conf, m, role, data, layer)
        identity = train_identity(tconf)
        memo = (name, m.protocol, conf_hash(identity))
        if memo not in self.found:  # methods sharing a network look it up (and hash it) once
            self.found[memo] = lookup(self.root, self.conf.dataset, self.conf.profile, name,
                                      m.protocol, identity, self.fingerprint,
                                      network_code_version(m))
        entry, why = self.found[memo]
        if entry is not None:
            return entry.path, tconf
        self.why[f"{name}@{m.protocol}"] = why
        return None

    def tell(self, label: str, run_dir: Path, trained: bool) -> None:
        """Say once why the zoo's entry of ``label`` did not apply, and what the run does
        instead: train ``run_dir`` here, or reuse the network trained there before."""
        if label in self.said or label not in self.why:
            return
        self.said.add(label)
        then = ("training it here at the bench's budget" if trained else
                f"using the network trained here before ({_relative(run_dir)})")
        print(f"zoo: {label}: {self.why[label]}; {then}", file=sys.stderr)


def zoo_train_conf(spec: dict[str, Any], conf: DictConfig, m: Any, role: str, data: str,
                   layer: dict[str, Any]) -> Any:
    """The training config the zoo gives network ``role`` of ``m`` in the run ``conf``: the
    bench's config, the zoo's layer for ``<network>@<protocol>`` over it, the run's own
    ``net.<name>`` layer on top."""
    from ..methods import network_train_conf

    zlayer = zoo_layer(spec, conf.dataset, conf.profile, m.network_name(role), m.protocol)
    return network_train_conf(m, conf.profile, data,
                              conf_to_dict(OmegaConf.merge(zlayer, layer)), role)


def _train_steps(tconf: Any, run_dir: Path, data: Path) -> int | None:
    """Optimiser steps the network of ``run_dir`` was trained (its log's epochs)."""
    from ..train import read_log

    log = read_log(run_dir)
    if not log:
        return None
    try:
        import h5py

        with h5py.File(data / tconf.train_file, "r") as f:
            n = int(f.attrs["num_pairs"])
    except (OSError, KeyError):
        return None
    return steps_of(train_identity(tconf), n, len(log))


def _family_code(method: Any) -> str:
    """The sha256 of a family module outside the package ("" for the zoo's families, whose
    code is the suite's commit): editing your family retrains and re-predicts."""
    from ..filehash import sha256_file

    return sha256_file(method.family_path) if method.family_path else ""


def _run_folder(parent: Path, name: str, key: str) -> Path:
    """The run folder of a network key: an existing ``*-<key>`` folder (whatever method named
    it first; a finished one first), else ``<name>-<key>``."""
    found = sorted(parent.glob(f"*-{key}"), key=lambda d: not (d / "model.pt").is_file())
    return found[0] if found else parent / f"{name}-{key}"


def _train_job(args: tuple) -> None:
    from ..methods import load_family
    from ..train import train

    (family, family_path), tconf = args
    train(tconf, load_family(family, family_path))


def _predict_job(args: tuple) -> int:
    """Predict a job of :func:`share_groups` (its methods at once); returns how many."""
    from ..methods import load_method
    from ..methods.predict import PredictTask, predict_group

    methods, test_file, device, max_pairs, threads = args
    if device == "cpu" and threads:
        torch.set_num_threads(threads)
    # the parent loaded and checked the methods; this process only predicts with them
    tasks = [PredictTask(load_method(path, check_training=False).under(protocol), runs, out,
                         options) for path, protocol, options, runs, out in methods]
    predict_group(tasks, test_file, device=device, max_pairs=max_pairs)
    return len(tasks)


def share_groups(networks: dict[str, tuple[str, ...]], seconds: dict[str, float], jobs: int
                 ) -> list[list[str]]:
    """The methods (``networks``: method -> its network run folders) in prediction jobs:
    methods that share a network run go in one job (:func:`corri2p.methods.predict_group`
    runs a shared network once a pair), unless that job would take more than
    ``1 / jobs`` of all the ``seconds`` (the last run's, :func:`_predict_seconds`; a method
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


def longest_first(jobs: list[tuple[str, Any]], seconds: dict[str, float], prefix: str = ""
                  ) -> list[tuple[str, Any]]:
    """``jobs`` (description, argument) by the ``seconds`` their names (descriptions without
    ``prefix``) took last time, longest first; a job without a time counts as the longest;
    ties keep their order."""
    return sorted(jobs, key=lambda j: -seconds.get(j[0].removeprefix(prefix), math.inf))


def _predict_seconds(results: Path) -> dict[str, float]:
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


def _run_jobs(fn: Any, jobs: list[tuple[str, Any]], n_jobs: int, bar: tqdm) -> None:
    """Run ``fn(arg)`` for each (description, arg): in this process, or in ``n_jobs`` spawned
    processes (each keeps its own torch threads setting; a failure stops the run). ``fn``
    returns the number of the bar's stages it did (None: one)."""
    if n_jobs <= 1 or len(jobs) <= 1:
        for desc, arg in jobs:
            bar.set_description(desc)
            bar.update(fn(arg) or 1)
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
                bar.update(fut.result() or 1)  # re-raises the job's error here
            if pending:
                bar.set_description(", ".join(list(pending.values())[:n_jobs]))
