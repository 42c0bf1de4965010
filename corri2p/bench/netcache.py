"""The harness's networks: which trained network each method's role uses (a zoo entry that
applies, or the harness's own cache), and training what is missing.

A network run is the folder ``outputs/<dataset>/<profile>/networks/<name>-<key>/`` (``key``:
:func:`corri2p.bench.netzoo.network_key` of its training identity, data fingerprint and network
version) or a zoo entry of the same key. A cached run is reused when its ``model.pt`` matches
its checksum record and the code here reproduces its recorded behaviour (``behaviour.json``,
written when it was trained: :func:`corri2p.bench.netzoo.reproduces`); otherwise it is trained
again, and the run says why.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from omegaconf import DictConfig, OmegaConf

from ..conf import conf_hash
from ..errors import InputError
from ..filehash import checksum_matches, record_checksum
from ..logs import get_logger
from ..provenance import Layer, relative_source
from ..settings import cwd_relative
from ..train import train_identity
from .netzoo import (
    NetworkCode,
    ZooEntry,
    behaviour_record,
    lookup,
    network_key,
    reproduces,
    steps_of,
    zoo_layer,
    zoo_root,
    zoo_spec,
)

if TYPE_CHECKING:
    from ..methods.config import Method
    from ..methods.family import Family

__all__ = ["NetworkRun", "TrainJob", "NetworkSource", "zoo_train_conf", "zoo_train_layer",
           "resolve_network",
           "reusable_model", "resumable", "run_folder", "train_job", "train_seconds",
           "train_steps", "write_behaviour"]

log = get_logger(__name__)


@dataclass
class NetworkRun:
    """One trained network a run uses: its folder, key and training config, the method that
    first named it (its family trains it), ``network@protocol``, whether it is a zoo entry,
    and whether this run trains it."""

    folder: Path
    key: str
    tconf: DictConfig
    method: Method
    label: str
    from_zoo: bool = False
    train: bool = False


@dataclass(frozen=True)
class TrainJob:
    """What a training process needs: the family (name, module path), the training config
    (with its run folder) and the code whose behaviour it records."""

    family: tuple[str, str]
    tconf: DictConfig
    version: str
    digest: str


@dataclass
class NetworkSource:
    """The zoo's side of a run: for each network, the zoo entry that applies (its folder and
    the training config it was trained with), or None after saying once why none applies."""

    conf: DictConfig
    fingerprint: str
    memo: Path
    root: Path = field(init=False)
    spec: dict[str, Any] = field(init=False)
    said: set[str] = field(default_factory=set)
    why: dict[str, str] = field(default_factory=dict)  # network@protocol -> why not applied
    found: dict[tuple[str, str, str], tuple[ZooEntry | None, str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.root = zoo_root(self.conf.zoo)
        self.spec = zoo_spec(self.root)

    def entry(self, m: Method, role: str, data: str, layer: dict[str, Any]
              ) -> tuple[Path, DictConfig] | None:
        name = m.network_name(role)
        tconf = zoo_train_conf(self.spec, self.conf, m, role, data, layer)
        identity = train_identity(tconf)
        memo = (name, m.protocol, conf_hash(identity))
        if memo not in self.found:  # methods sharing a network look it up (and hash it) once
            self.found[memo] = lookup(self.root, self.conf.dataset, self.conf.profile, name,
                                      m.protocol, identity, self.fingerprint,
                                      NetworkCode.of(m), self.memo)
        entry, why = self.found[memo]
        if entry is not None:
            return entry.path, tconf
        self.why[f"{name}@{m.protocol}"] = why
        return None

    def tell(self, run: NetworkRun) -> None:
        """Say once why the zoo's entry of ``run.label`` did not apply, and what the run does
        instead: train it here, or reuse the network trained here before."""
        if run.label in self.said or run.label not in self.why:
            return
        self.said.add(run.label)
        then = ("training it here at the bench's budget" if run.train else
                f"using the network trained here before ({cwd_relative(run.folder)})")
        log.info("zoo: %s: %s; %s", run.label, self.why[run.label], then)


def zoo_train_conf(spec: dict[str, Any], conf: DictConfig, m: Method, role: str, data: str,
                   layer: dict[str, Any]) -> DictConfig:
    """The training config the zoo gives network ``role`` of ``m`` in the run ``conf``: the
    bench's config, the zoo's layer for ``<network>@<protocol>`` over it, the run's own
    ``net.<name>`` layer on top."""
    from ..methods import network_train_conf

    name = m.network_name(role)
    layers = [zoo_train_layer(spec, conf, name, m.protocol)]
    if layer:
        layers.append(Layer(f"net.{name}", "command line / bench preset", layer))
    return network_train_conf(m, conf.profile, data, layers, role)


def zoo_train_layer(spec: dict[str, Any], conf: DictConfig, network: str, protocol: str
                    ) -> Layer:
    """The zoo's layer over the training config of ``network@protocol`` in the run ``conf``
    (its values ``{}`` where ``zoo.yaml`` names none)."""
    return Layer(f"zoo {conf.dataset}.{conf.profile}.{network}@{protocol}",
                 relative_source(zoo_root(conf.zoo) / "zoo.yaml"),
                 zoo_layer(spec, conf.dataset, conf.profile, network, protocol))


def resolve_network(m: Method, role: str, conf: DictConfig, data: Path, fingerprint: str,
                    layer: dict[str, Any], zoo: NetworkSource | None,
                    known: dict[str, NetworkRun]) -> NetworkRun:
    """The network run of ``m``'s ``role``: its zoo entry where one applies, else the
    harness's cache folder of its key (``known``: the runs resolved so far by key, which it
    joins: methods whose networks have the same identity share one run)."""
    from ..methods import network_train_conf

    name = m.network_name(role)
    label = f"{name}@{m.protocol}"
    entry = zoo.entry(m, role, str(data), layer) if zoo else None
    if entry is not None:
        folder, tconf = entry
        key = folder.name.rsplit("-", 1)[1]
        run = known.setdefault(key, NetworkRun(folder, key, tconf, m, label, from_zoo=True))
        if not run.from_zoo:  # an earlier method's network of the same key: the zoo's too
            run.folder, run.tconf, run.from_zoo = folder, tconf, True
        return run
    tconf = network_train_conf(m, conf.profile, str(data), layer, role)
    key = network_key(train_identity(tconf), fingerprint, NetworkCode.of(m).version)
    if key not in known:
        root = (Path(conf.outputs) if conf.outputs else _outputs()) / conf.dataset / conf.profile
        known[key] = NetworkRun(run_folder(root / "networks", name, key), key, tconf, m, label)
    return known[key]


def _outputs() -> Path:
    from ..settings import outputs_dir

    return outputs_dir()


def run_folder(parent: Path, name: str, key: str) -> Path:
    """The run folder of a network key: an existing ``*-<key>`` folder (whatever method named
    it first; a finished one first), else ``<name>-<key>``."""
    found = sorted(parent.glob(f"*-{key}"), key=lambda d: not (d / "model.pt").is_file())
    return found[0] if found else parent / f"{name}-{key}"


def reusable_model(run: NetworkRun, memo: Path | None) -> bool:
    """Whether the cached ``run`` can be used as it is: its ``model.pt`` matches its checksum
    record (a run from before the records is adopted if it loads as a safe checkpoint) and
    the code here reproduces its recorded behaviour (a run without a readable record gets one
    now if this very code trained it: killed while probing). A damaged run is removed; one
    whose behaviour moved is moved to ``networks/.stale/``; either is trained again."""
    from ..train.checkpoint import load_checkpoint

    model = run.folder / "model.pt"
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
    why = "does not match its checksum record, or is no safe checkpoint (damaged or replaced)"
    damaged = not ok
    if ok:
        code = NetworkCode.of(run.method)
        record = _behaviour(run.folder)
        if record is not None:
            moved = reproduces(record, model, train_identity(run.tconf), code, memo, run.label)
            ok, why = not moved, "; ".join(moved)
        elif _trained_by(run.folder) == code.digest:  # killed while recording its probes
            write_behaviour(run.folder, run.tconf, code.family, code.version, code.digest)
        else:
            ok, why = False, "has no record of its behaviour and was trained by other code"
    if not ok and damaged:
        log.info("%s: %s; training it again", model, why)
        shutil.rmtree(run.folder)
    elif not ok:  # a verdict on its behaviour: the old run is kept, not deleted
        stale = run.folder.parent / ".stale" / run.folder.name
        log.info("%s: %s; training it again (the old run is kept in %s)", model, why, stale)
        if stale.exists():
            shutil.rmtree(stale)
        stale.parent.mkdir(parents=True, exist_ok=True)
        run.folder.rename(stale)
    return bool(ok)


def _behaviour(run_dir: Path) -> dict[str, Any] | None:
    """The run's ``behaviour.json`` (None when it has none or it cannot be read)."""
    try:
        record = json.loads((run_dir / "behaviour.json").read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def _trained_by(run_dir: Path) -> str:
    """The source digest of the code that trains or trained ``run_dir`` ("" if unknown)."""
    try:
        return str(json.loads((run_dir / "trained_by.json").read_text())["source_digest"])
    except (OSError, ValueError, KeyError, TypeError):
        return ""


def resumable(run_dir: Path) -> bool:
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
        log.info("%s; training %s from the start", e, run_dir.name)
        return False


def write_behaviour(run_dir: Path, tconf: DictConfig, family: Family, version: str,
                    digest: str) -> dict[str, Any]:
    """Probe the finished run ``run_dir`` and write its ``behaviour.json``."""
    from .netprobe import probe_network

    record = behaviour_record(version, digest, probe_network(run_dir / "model.pt", tconf,
                                                             family))
    tmp = run_dir / ".behaviour.json.tmp"
    tmp.write_text(json.dumps(record, sort_keys=True) + "\n")
    tmp.replace(run_dir / "behaviour.json")
    return record


def train_job(job: TrainJob) -> None:
    """Train one network (in a pool process) and record its behaviour."""
    from ..methods import load_family
    from ..train import train

    family = load_family(*job.family)
    run_dir = train(job.tconf, family)
    write_behaviour(run_dir, job.tconf, family, job.version, job.digest)


def train_job_of(run: NetworkRun, conf: DictConfig) -> TrainJob:
    """The :class:`TrainJob` of ``run`` in the bench run ``conf`` (its folder made ready:
    removed when ``overwrite`` or unresumable)."""
    if run.folder.exists() and (conf.overwrite or not resumable(run.folder)):
        shutil.rmtree(run.folder)
    run.folder.mkdir(parents=True, exist_ok=True)
    code = NetworkCode.of(run.method)
    (run.folder / "trained_by.json").write_text(json.dumps(
        {"version": code.version, "source_digest": code.digest}) + "\n")
    resume = (run.folder / "checkpoint.pt").is_file()
    tconf = OmegaConf.merge(run.tconf, {"out": str(run.folder), "resume": resume,
                                        "device": conf.device, "progress": conf.jobs <= 1})
    return TrainJob(run.method.ref(), tconf, code.version, code.digest)


def train_seconds(run_dir: Path) -> float | None:
    """Training wall time of a network run: the sum of ``epoch_s`` over its ``log.jsonl``
    (the time it took when trained, also when this invocation reused it)."""
    from ..train import read_log

    records = read_log(run_dir)
    return round(sum(rec.get("epoch_s", 0.0) for rec in records), 1) if records else None


def train_steps(tconf: DictConfig, run_dir: Path, data: Path) -> int | None:
    """Optimiser steps the network of ``run_dir`` was trained (its log's epochs)."""
    from ..train import read_log

    records = read_log(run_dir)
    if not records:
        return None
    try:
        import h5py

        with h5py.File(data / tconf.train_file, "r") as f:
            n = int(f.attrs["num_pairs"])
    except (OSError, KeyError):
        return None
    return steps_of(train_identity(tconf), n, len(records))
