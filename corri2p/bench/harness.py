"""The main job: check the whole config, prepare what is missing, train or reuse each network,
predict with every method on the same frozen test pairs (pass one), score the predictions
(pass two) and write the scored results into the leaderboard folder
(:mod:`corri2p.eval.results`), from which the reporting layer writes the tables.

Caches, each keyed by a hash of everything it depends on, so a changed config never reuses a
stale result and an unchanged one is never recomputed:

- prepared data: ``data/prepared/<preset name>-s<seed>/`` (the prep's own manifest guards it,
  and its files are verified against it; a prep that skipped frames is retried, and the skips
  are stated in the leaderboards and ``run.json``);
- networks (:mod:`corri2p.bench.netcache`): ``outputs/<dataset>/<profile>/networks/<name>-
  <hash(train conf, data, network version)>/``, or the shipped network zoo's entry of the same
  key (``zoo/``, :mod:`corri2p.bench.netzoo`; ``networks=zoo``, the default) trained at the
  zoo's budget, each valid while the code reproduces its recorded behaviour
  (:mod:`corri2p.bench.netprobe`); a network without an entry that applies is trained here at
  the bench's budget, and the run says why the entry did not apply;
- predictions (:mod:`corri2p.bench.methodruns`):
  ``outputs/<dataset>/<profile>/methods/<name>-<hash(method, network, test)>/``
  with ``predictions.h5`` and the resolved ``conf.yaml``.

A cached ``model.pt`` or ``predictions.h5`` is reused only if it matches the ``.sha256`` record
written beside it when it was made (:mod:`corri2p.filehash`); otherwise it is made again, and
the run says why.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from ..conf import at_least, check_bounds, conf_to_dict
from ..errors import ConfigError, Corri2pError
from ..locks import folder_lock
from ..logs import get_logger
from ..provenance import Layer, merge_layers, relative_source, source_of
from ..settings import cwd_relative, leaderboards_dir, outputs_dir, prepared_dir, raw_dir
from ..train import PROFILES
from .merge import first_pair_ids, kept_timings, log_run, merge_runs, other_rows
from .methodruns import MethodRun, method_run, predict_missing, score_run
from .netcache import (
    NetworkRun,
    NetworkSource,
    resolve_network,
    reusable_model,
    train_job,
    train_job_of,
    train_seconds,
    zoo_train_conf,
)
from .netzoo import data_fingerprint
from .scheduler import Job, run_jobs, stage_line

if TYPE_CHECKING:
    from ..eval.results import Entry
    from ..methods.config import Method

__all__ = ["BenchConf", "DATASETS", "Plan", "Workspace", "build_bench_conf", "bench_conf_layers",
           "prepared_folder",
           "bench_preset_path", "plan_benchmark", "run_benchmark", "prepare_dataset",
           "open_workspace", "resolve_networks", "resolve_method_runs", "train_missing",
           "score_runs", "write_results", "check_contracts", "zoo_train_conf"]

log = get_logger(__name__)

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
    trust_unverified: bool = False  # accept a `data` folder without a prep manifest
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
    # the robustness run (corri2p.bench.robust, docs/ROBUSTNESS.md): corruptions (names,
    # families or `all`) whose derived test sets every method is also scored on; [] for none
    robust: list[str] = field(default_factory=list)
    robust_severities: list[int] = field(default_factory=lambda: [1, 2, 3])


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


def bench_conf_layers(preset: str = "", overrides: Sequence[str] = (),
                      **values: Any) -> list[Layer]:
    """The layers of the bench config, lowest first: :class:`BenchConf`, the preset,
    ``values`` (the command line's flags), then ``key=value`` overrides
    (``benchmark/run.py --explain`` lists them)."""
    layers = [Layer("BenchConf defaults", source_of(BenchConf), BenchConf)]
    try:
        if preset:
            path = bench_preset_path(preset)
            layers.append(Layer(f"bench preset {path.stem}", relative_source(path),
                                OmegaConf.load(path)))
        if values:
            layers.append(Layer("command-line flags", " ".join(f"--{k}" for k in values),
                                values))
        if overrides:
            layers.append(Layer("command line", " ".join(overrides),
                                OmegaConf.from_dotlist(list(overrides))))
    except Corri2pError:
        raise
    except Exception as e:  # bad YAML in a preset, a bad key=value: omegaconf's or yaml's
        first = (str(e).splitlines() or [type(e).__name__])[0]
        raise Corri2pError(f"bench: {first}") from None
    return layers


def build_bench_conf(preset: str = "", overrides: Sequence[str] = (),
                     **values: Any) -> DictConfig:
    """The frozen bench config: :func:`bench_conf_layers` merged; an unknown key raises naming
    it and the valid ones."""
    try:
        conf = merge_layers(bench_conf_layers(preset, overrides, **values), struct=False)
    except ConfigError as e:
        msg = e.detail
        if msg.startswith("Key '"):  # an unknown key (omegaconf suggests a close one)
            msg += f"; valid keys: {', '.join(OmegaConf.structured(BenchConf))}"
        raise Corri2pError(f"bench: {msg}") from None
    check_bounds(conf, BENCH_BOUNDS, "bench: ")
    return conf


def _prep_preset(dataset: str, profile: str) -> str:
    base = "nuscenes" if "nuscenes" in dataset else "kitti"
    return base if profile == "paper" else f"{base}-cpu"


def prepared_folder(conf: DictConfig) -> Path:
    """The harness's prepared folder of a run without ``data``: named by dataset, the
    profile's prep preset and the seed (made by :func:`prepare_dataset`)."""
    from ..data.presets import load_preset, preset_name

    preset = _prep_preset(conf.dataset, conf.profile)
    return prepared_dir(f"{conf.dataset}-{preset_name(load_preset(preset))}-s{conf.seed}")


def prepare_dataset(conf: DictConfig) -> Path:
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
        elif not conf.trust_unverified:
            raise Corri2pError(f"{data}: no manifest.json to verify the prepared files by (not "
                               "made by prep/kitti.py or prep/nuscenes.py, or damaged); pass "
                               "--trust-unverified to run on it anyway")
        return data
    from ..data import kitti, nuscenes

    preset = _prep_preset(conf.dataset, conf.profile)
    raw = Path(conf.raw) if conf.raw else raw_dir(conf.dataset)
    if conf.dataset.startswith("synth-") and not conf.raw and not _raw_present(raw):
        from ..synth import generate_kitti, generate_nuscenes

        gen = generate_nuscenes if conf.dataset == "synth-nuscenes" else generate_kitti
        with folder_lock(raw, "generating the synthetic data"):
            if not _raw_present(raw, say=False):  # (another run may have made it meanwhile)
                gen(raw, size=conf.synth_size, seed=conf.seed, workers=conf.workers,
                    overwrite=True)
                if not _raw_present(raw, say=False):
                    raise Corri2pError(f"{raw}: the generated data is not whole: "
                                       f"{_raw_incomplete(raw)}")
    elif not raw.exists():
        raise Corri2pError(f"{raw}: no raw {conf.dataset} data; pass --raw ROOT")
    out = prepared_folder(conf)
    prep = nuscenes.prepare if "nuscenes" in conf.dataset else kitti.prepare
    # the folder is the harness's own cache, named by preset and seed: when its fingerprint
    # (raw data, preset, tasks, format) or its files no longer match, it is prepared again
    prep(raw, out, preset=preset, seed=conf.seed, workers=conf.workers, allow_skips=True,
         retry_skips=True, overwrite=True, dataset_name=conf.dataset)
    if not (out / "test.h5").is_file():
        raise Corri2pError(f"{out}: its prep made no test pairs: {raw} holds none of the test "
                           "split's frames (see the prep manifest's inputs)")
    return out


def skipped_frames(data: Path) -> list[dict[str, str]]:
    """The frames the prep of ``data`` skipped (file and reason), from its manifest."""
    manifest = data / "manifest.json"
    return json.loads(manifest.read_text()).get("skipped", []) if manifest.is_file() else []


def _raw_present(raw: Path, say: bool = True) -> bool:
    """Whether the harness's synthetic root ``raw`` is there and whole; one an interrupted
    generation left behind is generated again (saying why), never prepared in part."""
    if not (raw / "synth.json").exists():
        return False
    why = _raw_incomplete(raw)
    if why is not None and say:
        log.warning("%s: %s (an interrupted generation); generating it again", raw, why)
    return why is None


def _raw_incomplete(raw: Path) -> str | None:
    from ..synth import incomplete

    return incomplete(raw)


@dataclass
class Plan:
    """The resolved run: the methods (each under one protocol) with their checked options."""

    methods: list[Method]
    options: dict[str, dict[str, Any]]


@dataclass
class Workspace:
    """Where a run works: its config, the prepared data and test file with their
    fingerprints, the outputs folder of its dataset and profile, the leaderboard folder and
    what the run keeps (``others``) and removes (``dropped``) of its rows."""

    conf: DictConfig
    data: Path
    out_root: Path
    lb: Path
    fingerprint: str  # what the networks depend on (netzoo.data_fingerprint)
    test_fingerprint: str  # what the predictions depend on (the test file's checksum)
    test_set: str
    skipped: list[dict[str, str]]
    others: list[str]
    dropped: list[str]
    t0: float
    test_path: Path | None = None  # another test file than data/test.h5 (a derived set)

    @property
    def test_file(self) -> Path:
        return self.test_path or self.data / "test.h5"

    @property
    def memo(self) -> Path:
        """Where the verdicts of the networks' probes are kept."""
        return self.out_root.parent.parent / "probes"


def plan_benchmark(conf: DictConfig) -> Plan:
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
        log.warning("method.%s: no method of this run is %s (its overrides are unused)", name,
                    name)
    options = {}
    for m in specs:
        options[m.name] = m.options(_method_layer(conf.method, m))
        for role in m.networks():
            network_train_conf(m, conf.profile, "", _layer(conf.net, m.network_name(role)), role)
    return Plan(specs, options)


def _method_layer(section: Any, m: Method) -> dict[str, Any]:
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
    calls). The steps: plan, workspace, networks, method runs, contracts, training,
    predictions, scores, results."""
    if not isinstance(conf, DictConfig):
        conf = build_bench_conf(**asdict(conf))
    t0 = time.perf_counter()
    plan = plan_benchmark(conf)  # (a bad config fails here, before anything is written)
    # one writer at a time (corri2p.locks): a second run of this dataset and profile waits,
    # then finds this one's networks and predictions cached
    with folder_lock(bench_out_root(conf), "running the benchmark"):
        return _run_benchmark(conf, plan, t0)


def bench_out_root(conf: DictConfig) -> Path:
    """The bench output root of ``conf``'s run (its network and prediction caches):
    ``outputs/<dataset>/<profile>``."""
    return (Path(conf.outputs) if conf.outputs else outputs_dir()) / conf.dataset / conf.profile


def _run_benchmark(conf: DictConfig, plan: Plan, t0: float) -> Path:
    ws = open_workspace(conf, plan, t0)
    networks = resolve_networks(ws, plan)
    runs = resolve_method_runs(ws, plan, networks)
    trains = sum(n.train for n in {id(n): n for n in networks.values()}.values())
    bar = tqdm(total=trains + sum(r.predict for r in runs) + len(runs) + 1, desc="benchmark",
               unit="stage", dynamic_ncols=True, file=sys.stderr, disable=None)
    check_contracts([r for r in runs if any(n.train for n in r.networks.values())],
                    ws.test_file, conf.device)
    train_missing(ws, networks, bar)
    predict_missing(runs, conf, ws.data, ws.test_file, ws.test_fingerprint, ws.lb, bar)
    entries = score_runs(ws, runs, bar)
    write_results(ws, plan, networks, entries, bar)
    bar.close()
    return ws.lb


def open_workspace(conf: DictConfig, plan: Plan, t0: float) -> Workspace:
    """Prepare the data (what is missing), fingerprint it, and check that the run's rows can
    share the leaderboard folder's tables (:func:`corri2p.bench.merge.other_rows`)."""
    from ..eval.predictions import checked_test_set

    data = prepare_dataset(conf)
    skipped = skipped_frames(data)
    for s in skipped:
        log.info("skipped frame: %s: %s", s["file"], s["reason"])
    out_root = bench_out_root(conf)
    lb = Path(conf.leaderboards) if conf.leaderboards else leaderboards_dir() / conf.dataset
    test_set = checked_test_set(data / "test.h5")  # a test.h5 changed since its prep: refused
    others, dropped = other_rows(lb, {m.name for m in plan.methods}, test_set, conf)
    return Workspace(conf, data, out_root, lb, data_fingerprint(data), _test_fingerprint(data),
                     test_set, skipped, others, dropped, t0)


def _test_fingerprint(data: Path) -> str:
    """What the predictions depend on of the test file: the prep manifest's checksum of
    ``test.h5``, or (a folder made elsewhere) its size and modification time."""
    manifest = data / "manifest.json"
    if manifest.exists():
        return json.loads(manifest.read_text())["checksums"].get("test.h5", "")
    st = (data / "test.h5").stat()
    return f"{st.st_size}:{st.st_mtime_ns}"


def resolve_networks(ws: Workspace, plan: Plan) -> dict[tuple[str, str], NetworkRun]:
    """The network run of every (method, role) (networks with the same training identity,
    e.g. a density variant equal to CorrI2P, share one), each marked ``train`` when this run
    must train it; says once why a zoo entry did not apply."""
    conf = ws.conf
    zoo = NetworkSource(conf, ws.fingerprint, ws.memo) if conf.networks == "zoo" else None
    by_key: dict[str, NetworkRun] = {}
    roles = {(m.name, role): resolve_network(m, role, conf, ws.data, ws.fingerprint,
                                             _layer(conf.net, m.network_name(role)), zoo,
                                             by_key)
             for m in plan.methods for role in m.networks()}
    for run in by_key.values():
        run.train = not run.from_zoo and (conf.overwrite or not reusable_model(run, ws.memo))
        if zoo is not None and not run.from_zoo:
            zoo.tell(run)
    return roles


def resolve_method_runs(ws: Workspace, plan: Plan,
                        networks: dict[tuple[str, str], NetworkRun]) -> list[MethodRun]:
    """Every method's run (its predictions' cache folder), marked ``predict`` when this run
    must predict it."""
    return [method_run(m, plan.options[m.name],
                       {r: networks[m.name, r] for r in m.networks()}, ws.conf, ws.out_root,
                       ws.test_fingerprint) for m in plan.methods]


def train_missing(ws: Workspace, networks: dict[tuple[str, str], NetworkRun], bar: tqdm
                  ) -> None:
    """Train the networks marked ``train``, ``jobs`` at once, each recording its behaviour."""
    todo = list({id(n): n for n in networks.values() if n.train}.values())
    jobs = [Job(f"train {n.folder.name.rsplit('-', 1)[0]}", train_job_of(n, ws.conf))
            for n in todo]
    run_jobs(train_job, jobs, ws.conf.jobs, bar, stage_line(bar))


def score_runs(ws: Workspace, runs: list[MethodRun], bar: tqdm) -> list[Entry]:
    """Pass two: every method run's scores, as leaderboard entries."""
    first_ids = first_pair_ids(ws.test_file, ws.conf.max_test_pairs)
    entries = []
    for run in runs:
        bar.set_description(f"score {run.method.name}")
        entries.append(score_run(run, ws.conf, ws.data, ws.test_file, ws.test_set, first_ids,
                                 cwd_relative))
        bar.update(1)
    return entries


def write_results(ws: Workspace, plan: Plan, networks: dict[tuple[str, str], NetworkRun],
                  entries: list[Entry], bar: tqdm) -> None:
    """Merge ``entries`` into the leaderboard folder's rows (keeping the others' and their
    timings where the results did not change) and write ``run.json`` and the run's record,
    holding the folder's lock (:mod:`corri2p.locks`)."""
    bar.set_description("results")
    with folder_lock(ws.lb, "writing its results"):
        _write_results(ws, plan, networks, entries)
    bar.update(1)


def _write_results(ws: Workspace, plan: Plan, networks: dict[tuple[str, str], NetworkRun],
                   entries: list[Entry]) -> None:
    from ..eval.results import load_entries, merge_entries, read_run, save_entries, write_run

    conf, lb = ws.conf, ws.lb
    # checked again under the folder's lock: a run of another profile or max_test_pairs, or a
    # submission, may have written the folder since this run started (its refusal stands)
    others, dropped = other_rows(lb, {m.name for m in plan.methods}, ws.test_set, conf)
    ws.others, ws.dropped = others, dropped
    old = load_entries(lb)
    entries = kept_timings(entries, old, conf.timings)
    names = {e.name for e in entries}
    for e in old:
        if e.source == "submission" and e.name in names:
            log.info("%s: submission %r is replaced by the method of that name this run ran "
                     "(its record stays in submissions.json)", lb, e.name)
    merged = merge_entries(old, entries, drop=set(ws.dropped))
    save_entries(lb, merged)
    run = _run_record(ws, plan, networks)
    write_run(lb, merge_runs(read_run(lb), run, [e for e in merged if e.name in ws.others]))
    seconds_taken = round(time.perf_counter() - ws.t0, 1)
    log_run(ws.out_root, {"leaderboards": cwd_relative(lb), "methods": run["methods"],
                          "seconds": seconds_taken, "test_set": ws.test_set})
    log.info("benchmark: %d rows in %s s%s", len(entries), seconds_taken,
             f"; kept {len(ws.others)} other rows in {lb}" if ws.others else "")


def _run_record(ws: Workspace, plan: Plan, networks: dict[tuple[str, str], NetworkRun]
                ) -> dict[str, Any]:
    """``run.json`` of this run alone (:func:`corri2p.bench.merge.merge_runs` merges it)."""
    from ..eval.results import protocol_of
    from ..robust.derive import read_derivation

    conf = ws.conf
    runs = list({id(n): n for n in networks.values()}.values())
    used = {m.network_name(r) for m in plan.methods for r in m.networks()}
    configs = {m.config_name for m in plan.methods} | {m.name for m in plan.methods}
    return {
        "methods": [m.name for m in plan.methods], "profile": conf.profile,
        "protocols": list(conf.protocols),
        "max_test_pairs": int(conf.max_test_pairs),  # 0: every pair; else the first n
        "protocol": protocol_of(ws.test_file, conf.dataset, conf.profile),
        "data": cwd_relative(ws.data), "test_file": cwd_relative(ws.test_file),
        "test_set": ws.test_set,
        "network_train_seconds": {n.folder.name: train_seconds(n.folder) for n in runs},
        "networks": conf.networks,
        "networks_from_zoo": sorted(cwd_relative(n.folder) for n in runs if n.from_zoo),
        # what differs from the profile, for the networks and methods this run used
        "net_overrides": {k: v for k, v in conf_to_dict(conf.net).items() if k in used},
        "method_overrides": {k: v for k, v in conf_to_dict(conf.method).items()
                             if k in configs},
        "skipped_frames": {"count": len(ws.skipped), "frames": ws.skipped},
        **({"derivation": derivation} if (derivation := read_derivation(ws.test_file))
           else {}),
    }


def check_contracts(runs: list[MethodRun], test_file: Path, device: str) -> None:
    """Before any network of ``runs`` trains: each one's contract on the first test pair
    with its networks untrained (:func:`corri2p.methods.predict.check_contract`), so that a
    pipeline that breaks the contract fails in seconds, not after the training."""
    from ..methods.predict import check_contract

    if not runs:
        return
    t0 = time.perf_counter()
    for r in runs:
        check_contract(r.method, {role: n.tconf for role, n in r.networks.items()}, test_file,
                       r.options, device)
    log.info("contract: %d methods checked on one test pair before training (%.1f s)",
             len(runs), time.perf_counter() - t0)
