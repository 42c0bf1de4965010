"""The network zoo: trained networks shipped with the suite (``zoo/``), which the harness uses
instead of training them, exactly as it uses its own cache.

An entry is the folder ``zoo/<dataset>/<profile>/<network>-<key>/`` with

- ``model.pt`` (and its ``model.pt.sha256`` record), ``log.jsonl`` (the training log) and
  ``conf.yaml`` (the training config, without the paths of the machine that trained it);
- ``entry.json``: the network's name, family and protocol, its training ``config`` (the
  training identity: :func:`corri2p.train.train_identity`), the ``data_fingerprint`` it was
  trained on (:func:`data_fingerprint`), its network ``version`` (:func:`network_version`), its
  recorded behaviour (``probes``: :mod:`corri2p.bench.netprobe`) and the ``source_digest`` of
  the code that recorded it, the ``steps`` it was trained, its training seconds, the
  ``command`` that rebuilds it, the machine it was trained on and the ``sha256`` of
  ``model.pt``.

``key`` is the harness's own network key, a hash of the training identity, the data fingerprint
and the network version. An entry applies when all three match, its ``model.pt`` matches its
sha256, and the code here reproduces its behaviour: at once when the code's source digest is
the one recorded (the same bytes compute the same), else when its probes, recomputed here,
agree with the recorded ones (a refactor keeps every entry; a change that moves an output
makes the entry stale and says which probe moved). That verdict is remembered per (entry,
source digest) under ``outputs/probes/``, so a changed code is probed once.
:func:`lookup` says why no entry applies. How much each network is trained for the zoo is the
zoo's spec, ``zoo/zoo.yaml`` (:func:`zoo_layer`): a layer over the network's training config per
dataset, profile and ``<network>@<protocol>``; a network it does not name is trained at the
bench's own budget. ``benchmark/zoo.py`` builds (resumably), checks, lists and migrates the zoo.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..conf import conf_hash
from ..errors import Corri2pError
from ..filehash import record_checksum, sha256_file
from ..logs import get_logger
from ..settings import home

if TYPE_CHECKING:
    from ..methods.config import Method
    from ..methods.family import Family

__all__ = ["ENTRY_FORMAT", "CORE_VERSION", "SOURCE_FILES", "ZooEntry", "NetworkCode",
           "zoo_root", "network_version", "source_digest", "family_module", "network_key",
           "data_fingerprint", "zoo_spec", "zoo_layer", "read_entries", "lookup", "verify",
           "behaviour_record", "reproduces", "export_entry", "steps_of"]

log = get_logger(__name__)

ENTRY_FORMAT = 2
# the version of what every network computes through the suite's core (models, trainer,
# losses, data feeding); bump it with a change meant to move them (a family's own changes bump
# its `Family.version`); part of every network's key
CORE_VERSION = 1
PACKAGE = Path(__file__).resolve().parent.parent
# The code that builds, feeds and trains a network, besides its config. Their bytes (and the
# family module's) make the source digest: while it is the recorded one, a network's probes
# need not be recomputed (:func:`reproduces`); a change to them only costs one probe.
SOURCE_FILES = ("models", "train", "losses.py", "data/pairs.py", "data/cloud.py", "geometry.py",
                "exact.py", "methods/networks.py", "methods/family.py")
# the conf.yaml keys that are the training machine's, not the network's
_MACHINE_KEYS = ("data", "out", "device", "resume", "progress", "threads", "num_workers")


def zoo_root(path: str | Path = "") -> Path:
    """The zoo folder: ``path``, else ``zoo/`` of the suite's root (``CORRI2P_HOME``)."""
    return Path(path) if path else home() / "zoo"


def family_module(method: Method) -> Path:
    """The file of a method's family module (built in or the contributor's)."""
    if method.family_path:
        return Path(method.family_path).resolve()
    return PACKAGE / "methods" / f"{method.family.name}.py"


def network_version(family: Family) -> str:
    """``<CORE_VERSION>.<family.version>``: what a family's networks compute, as versioned by
    the developers (part of the network key)."""
    return f"{CORE_VERSION}.{int(getattr(family, 'version', 1))}"


def source_digest(family_file: Path, package: Path = PACKAGE) -> str:
    """sha256 of the torch and numpy versions and the files of :data:`SOURCE_FILES` (under
    ``package``) and the family module ``family_file``, each by path (relative to the package,
    or the file's name) and content."""
    import numpy
    import torch

    files: list[Path] = []
    for name in SOURCE_FILES:
        p = package / name
        files += sorted(p.rglob("*.py")) if p.is_dir() else [p]
    h = hashlib.sha256(f"torch {torch.__version__} numpy {numpy.__version__}\0".encode())
    for f in [*files, family_file]:
        rel = f.relative_to(package) if f.is_relative_to(package) else Path(f.name)
        h.update(str(rel).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


@dataclass(frozen=True)
class NetworkCode:
    """The code here of a family's networks: its family, :func:`network_version` and
    :func:`source_digest`."""

    family: Family
    version: str
    digest: str

    @classmethod
    def of(cls, method: Method) -> NetworkCode:
        return cls(method.family, network_version(method.family),
                   source_digest(family_module(method)))

    @classmethod
    def builtin(cls, family_name: str) -> NetworkCode:
        from ..methods import load_family

        family = load_family(family_name)
        return cls(family, network_version(family),
                   source_digest(PACKAGE / "methods" / f"{family_name}.py"))


def network_key(identity: dict, fingerprint: str, version: str) -> str:
    """The key of a trained network: the harness's run folders and the zoo's entries."""
    return conf_hash({"train": identity, "data": fingerprint, "version": version})


def data_fingerprint(data: Path) -> str:
    """What a network depends on of a prepared folder: the prep manifest's checksum of
    ``train.h5`` and the test set's fingerprint (its pairs and poses, which validation reads;
    :func:`corri2p.eval.predictions.test_set_fingerprint`), so that an attribute added to
    ``test.h5`` keeps the networks. A folder made elsewhere: the files' sizes and modification
    times."""
    from ..eval.predictions import test_set_fingerprint

    manifest = data / "manifest.json"
    if manifest.exists() and (data / "test.h5").is_file():
        sums = json.loads(manifest.read_text())["checksums"]
        return sums.get("train.h5", "") + ":" + test_set_fingerprint(data / "test.h5")
    stats = [(data / n).stat() for n in ("train.h5", "test.h5") if (data / n).exists()]
    return "-".join(f"{st.st_size}:{st.st_mtime_ns}" for st in stats)


def zoo_spec(root: Path) -> dict[str, Any]:
    """``zoo.yaml`` of the zoo (``{}`` when it has none)."""
    import yaml

    path = root / "zoo.yaml"
    if not path.is_file():
        return {}
    try:
        spec = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise Corri2pError(f"{path}: not valid YAML: {e}".splitlines()[0]) from e
    if not isinstance(spec, dict) or not isinstance(spec.get("datasets", {}), dict):
        raise Corri2pError(f"{path}: expected a mapping with `datasets: {{<dataset>: ...}}`")
    return spec


def zoo_layer(spec: dict[str, Any], dataset: str, profile: str, network: str,
              protocol: str) -> dict[str, Any]:
    """The zoo's layer over the training config of ``network`` under ``protocol`` (``{}``: the
    bench's own budget)."""
    ds = (spec.get("datasets") or {}).get(dataset) or {}
    layer = ((ds.get("profiles") or {}).get(profile) or {}).get(f"{network}@{protocol}")
    return dict(layer or {})


@dataclass(frozen=True)
class ZooEntry:
    path: Path
    meta: dict[str, Any]

    @property
    def model(self) -> Path:
        return self.path / "model.pt"

    @property
    def label(self) -> str:
        return f"{self.meta['network']}@{self.meta['protocol']}"


def read_entries(root: Path, dataset: str = "", profile: str = "", strict: bool = True,
                 formats: tuple[int, ...] = (ENTRY_FORMAT,)) -> list[ZooEntry]:
    """Every entry under ``root`` (of one dataset / profile when given), in path order. An
    ``entry.json`` that cannot be read, or of another format than ``formats``, is an error
    naming it (``strict``), else a warning and the entry is left out."""
    base = root / dataset / profile if dataset and profile else root / dataset if dataset else root
    out = []
    for f in sorted(base.rglob("entry.json")) if base.is_dir() else []:
        try:
            try:
                meta = json.loads(f.read_text())
            except (OSError, json.JSONDecodeError) as e:
                raise Corri2pError(f"{f}: cannot be read as a zoo entry: {e}") from e
            if not isinstance(meta, dict) or meta.get("format") not in formats:
                found = meta.get("format") if isinstance(meta, dict) else None
                hint = ("; `python benchmark/zoo.py migrate` records its probes"
                        if found == 1 and ENTRY_FORMAT in formats else "")
                raise Corri2pError(f"{f}: a zoo entry of format {found}, not "
                                   f"{' or '.join(map(str, formats))}{hint}")
            _check_place(root, f, meta)
        except Corri2pError as e:
            if strict:
                raise
            log.warning("%s; the entry is not used", e)
            continue
        out.append(ZooEntry(f.parent, meta))
    return out


def _check_place(root: Path, f: Path, meta: dict[str, Any]) -> None:
    """Raise unless the entry ``f`` (an ``entry.json``) lies where its ``meta`` puts it:
    ``<root>/<dataset>/<profile>/<network>-<key>/`` (an entry copied into another entry's
    folder, or under another network's name, would otherwise be found by its name)."""
    rel = f.parent.relative_to(root).parts
    try:
        key = network_key(meta["config"], meta["data_fingerprint"], meta["version"])
    except (KeyError, TypeError, ValueError):
        raise Corri2pError(f"{f}: a zoo entry without a readable config, data_fingerprint and "
                           "version") from None
    want = [str(meta.get("dataset")), str(meta.get("profile")), f"{meta.get('network')}-{key}"]
    if list(rel) != want:
        raise Corri2pError(
            f"{f}: this entry of {meta.get('network')} for {meta.get('dataset')} / "
            f"{meta.get('profile')} must lie in {'/'.join(want)}/ of the zoo (its key from its "
            f"config, data and version), not in {'/'.join(rel)}/ (moved, renamed or copied "
            "into the wrong folder?)")


def _first_differences(a: Any, b: Any, prefix: str = "", limit: int = 3) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b), key=str):
            out += _first_differences(a.get(k), b.get(k), f"{prefix}{k}.", limit - len(out))
            if len(out) >= limit:
                break
        return out
    return [] if a == b else [f"{prefix[:-1]}: {a!r} in the zoo, {b!r} here"]


def _fingerprint_difference(zoo: str, here: str) -> str:
    """Which part of two :func:`data_fingerprint` values differs (``train.h5``, the test set or
    both), each shown by the first 12 characters of that part."""
    parts = [("train.h5", 0), ("test set", 1)]
    a, b = zoo.split(":", 1), here.split(":", 1)
    if len(a) != 2 or len(b) != 2:
        return f"data fingerprint {zoo[:12]}... in the zoo, {here[:12]}... here"
    return "; ".join(f"its {name} {a[i][:12]}... in the zoo, {b[i][:12]}... here"
                     for name, i in parts if a[i] != b[i])


def verify(entry: ZooEntry, identity: dict, fingerprint: str, version: str) -> list[str]:
    """Why ``entry`` is not a network of this training identity, data and network version, or
    its ``model.pt`` not the recorded one (``[]``: it is; whether the code here reproduces it
    is :func:`reproduces`)."""
    meta, why = entry.meta, []
    if meta.get("config") != identity:
        diffs = _first_differences(meta.get("config"), identity)
        why.append("its config differs (" + "; ".join(diffs) + ")")
    if meta.get("data_fingerprint") != fingerprint:
        why.append("it was trained on other data ("
                   + _fingerprint_difference(str(meta.get("data_fingerprint")), fingerprint) + ")")
    if meta.get("version") != version:
        why.append(f"its network version is {meta.get('version')}, the code's {version} (an "
                   "intended change of what the network computes; rebuild with `make zoo`)")
    if not why:
        if not entry.model.is_file():
            why.append(f"{entry.model} is missing")
        elif sha256_file(entry.model) != meta.get("sha256"):
            why.append(f"{entry.model} does not match the entry's sha256 (damaged or replaced)")
    return why


def behaviour_record(version: str, digest: str, probes: dict[str, Any]) -> dict[str, Any]:
    """What a trained network records of its behaviour (an entry's keys, a run's
    ``behaviour.json``)."""
    return {"version": version, "source_digest": digest, "probes": probes}


def reproduces(record: dict[str, Any], model: Path, identity: dict[str, Any],
               code: NetworkCode, memo: Path | None, label: str = "", force: bool = False
               ) -> list[str]:
    """Why the code ``code`` does not reproduce the recorded behaviour ``record``
    (:func:`behaviour_record`) of the network ``model`` trained with ``identity`` (``[]``: it
    does). The same source digest reproduces it; otherwise both probes are recomputed and
    compared (:func:`corri2p.bench.netprobe.compare`), and the verdict is kept in ``memo``
    (a folder; None: not kept). ``force``: probe even for the same source digest."""
    from omegaconf import OmegaConf

    if record.get("source_digest") == code.digest and not force:
        return []
    if not record.get("probes"):
        return ["it records no probes of its behaviour"]
    from .netprobe import PROBE_FORMAT, compare, probe_network

    name = conf_hash({"model": sha256_file(model), "identity": identity, "code": code.digest,
                      "probes": record["probes"], "format": PROBE_FORMAT,
                      "probe_code": sha256_file(Path(__file__).with_name("netprobe.py"))},
                     length=32) + ".json"
    why: list[str] | None = None
    if memo is not None and (memo / name).is_file() and not force:
        try:
            why = [str(w) for w in json.loads((memo / name).read_text())["why"]]
        except (OSError, ValueError, KeyError, TypeError):
            why = None  # a torn memo: probe again
    if why is None:
        t0 = time.perf_counter()
        why = compare(record["probes"], probe_network(model, OmegaConf.create(identity),
                                                      code.family))
        log.info("%s: the network code changed since it was recorded; its probes %s (%.1f s)",
                 label or model.parent.name,
                 "reproduce it" if not why else "moved: " + why[0], time.perf_counter() - t0)
        if memo is not None:
            memo.mkdir(parents=True, exist_ok=True)
            tmp = memo / f".{name}.{os.getpid()}"
            tmp.write_text(json.dumps({"why": why, "model": str(model)}) + "\n")
            os.replace(tmp, memo / name)
    return [f"the code here does not reproduce it ({w})" for w in why]


def lookup(root: Path, dataset: str, profile: str, network: str, protocol: str,
           identity: dict, fingerprint: str, code: NetworkCode, memo: Path | None = None
           ) -> tuple[ZooEntry | None, str]:
    """The entry of ``network`` under ``protocol`` that applies here (:func:`verify`, then
    :func:`reproduces`), or ``(None, why)``: why the zoo's entries of that network do not
    apply (or that it has none)."""
    key = network_key(identity, fingerprint, code.version)
    folder = root / dataset / profile / f"{network}-{key}"
    candidates = [e for e in read_entries(root, dataset, profile, strict=False)
                  if e.meta.get("network") == network and e.meta.get("protocol") == protocol]
    exact = [e for e in candidates if e.path == folder]
    first_why: list[str] = []
    for e in exact + [e for e in candidates if e.path != folder]:
        why = verify(e, identity, fingerprint, code.version) or reproduces(
            e.meta, e.model, identity, code, memo, f"zoo {network}@{protocol}")
        if not why:
            return e, ""
        first_why = first_why or why
    if not candidates:
        return None, f"the zoo ({root}) has no {network}@{protocol} for {dataset} / {profile}"
    e = (exact or candidates)[0]
    return None, f"zoo entry {e.path.name} does not apply: " + "; ".join(first_why)


def steps_of(identity: dict, num_train_pairs: int, epochs_done: int) -> int:
    """Optimiser steps of a run: ``epochs_done`` epochs of ``len(loader)`` batches (full batches
    of ``batch_size``), capped at ``max_steps_per_epoch``."""
    per_epoch = num_train_pairs // int(identity["batch_size"])
    cap = int(identity.get("max_steps_per_epoch") or 0)
    return epochs_done * (min(per_epoch, cap) if cap else per_epoch)


def export_entry(root: Path, run_dir: Path, *, dataset: str, profile: str, network: str,
                 protocol: str, family: str, identity: dict, fingerprint: str,
                 behaviour: dict[str, Any], steps: int, train_seconds: float | None,
                 command: str) -> ZooEntry:
    """Copy a finished run (``model.pt``, ``log.jsonl``, ``conf.yaml`` without the machine's
    paths) into the zoo as an entry with its ``behaviour`` (:func:`behaviour_record`), written
    into a temporary folder and renamed, so an interrupted export leaves no entry."""
    import torch

    key = network_key(identity, fingerprint, behaviour["version"])
    dest = root / dataset / profile / f"{network}-{key}"
    tmp = dest.with_name(dest.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for name in ("model.pt", "log.jsonl", "conf.yaml"):
        if not (run_dir / name).is_file():
            shutil.rmtree(tmp)
            raise Corri2pError(f"{run_dir}: no {name}; is the run finished?")
        if name == "conf.yaml":
            portable_conf(run_dir / name, tmp / name)
        else:
            shutil.copy2(run_dir / name, tmp / name)
    record_checksum(tmp / "model.pt")
    meta = {
        "format": ENTRY_FORMAT, "network": network, "family": family, "protocol": protocol,
        "dataset": dataset, "profile": profile, "config": identity,
        "data_fingerprint": fingerprint, **behaviour, "steps": int(steps),
        "train_seconds": train_seconds, "command": command,
        "sha256": sha256_file(tmp / "model.pt"),
        "size_bytes": (tmp / "model.pt").stat().st_size,
        "trained_on": {"cpu": _cpu_name(), "machine": platform.machine(),
                       "torch": torch.__version__,  # and its kernels' level (AVX2, AVX512)
                       "torch_cpu_capability": torch.backends.cpu.get_cpu_capability()},
        "exported": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    write_entry(tmp, meta)
    if dest.exists():
        shutil.rmtree(dest)
    os.replace(tmp, dest)
    return ZooEntry(dest, meta)


def write_entry(folder: Path, meta: dict[str, Any]) -> None:
    """``entry.json`` of ``meta`` into ``folder`` (atomically)."""
    tmp = folder / ".entry.json.tmp"
    tmp.write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, folder / "entry.json")


def portable_conf(src: Path, dest: Path) -> None:
    """A run's ``conf.yaml`` without the keys of the machine that trained it (its data and
    run folders, device, threads), which the entry's ``config`` never held."""
    from omegaconf import OmegaConf

    conf = OmegaConf.to_container(OmegaConf.load(src), resolve=True)
    for k in _MACHINE_KEYS:
        conf.pop(k, None)  # type: ignore[union-attr]
    dest.write_text(OmegaConf.to_yaml(OmegaConf.create(conf)))


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"
