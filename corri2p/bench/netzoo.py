"""The network zoo: trained networks shipped with the suite (``zoo/``), which the harness uses
instead of training them, exactly as it uses its own cache.

An entry is the folder ``zoo/<dataset>/<profile>/<network>-<key>/`` with

- ``model.pt`` (and its ``model.pt.sha256`` record), ``log.jsonl`` (the training log) and
  ``conf.yaml`` (the training config);
- ``entry.json``: the network's name, family and protocol, its training ``config`` (the
  training identity: :func:`corri2p.train.train_identity`), the ``data_fingerprint`` it was
  trained on (the prep manifest's checksums of ``train.h5`` and ``test.h5``), the
  ``code_version`` of its network (:func:`network_code_version`), the ``steps`` it was trained,
  its training seconds, the ``command`` that rebuilds it, the machine it was trained on and the
  ``sha256`` of ``model.pt``.

``key`` is the harness's own network key, a hash of the training identity, the data fingerprint
and the code version, so an entry applies only when all three match; :func:`lookup` says which
of them differs when none applies. How much each network is trained for the zoo is the zoo's
spec, ``zoo/zoo.yaml`` (:func:`zoo_layer`): a layer over the network's training config per
dataset, profile and ``<network>@<protocol>``; a network it does not name is trained at the
bench's own budget. ``benchmark/zoo.py`` builds (resumably), checks and lists the zoo.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..conf import conf_hash
from ..errors import Corri2pError
from ..filehash import record_checksum, sha256_file
from ..settings import home

__all__ = ["ENTRY_FORMAT", "CODE_FILES", "ZooEntry", "zoo_root", "network_code_version",
           "code_version", "family_module",
           "network_key", "zoo_spec", "zoo_layer", "read_entries", "lookup", "verify",
           "export_entry", "steps_of"]

ENTRY_FORMAT = 1
PACKAGE = Path(__file__).resolve().parent.parent
# What a network is, besides its config: the code that builds, feeds and trains it. A change
# to any of these files changes every network's code version (the family module is added per
# family), so the zoo's entries stop applying until `make zoo` rebuilds them.
CODE_FILES = ("models", "train", "losses.py", "data/pairs.py", "geometry.py", "exact.py",
              "methods/networks.py")


def zoo_root(path: str | Path = "") -> Path:
    """The zoo folder: ``path``, else ``zoo/`` of the suite's root (``CORRI2P_HOME``)."""
    return Path(path) if path else home() / "zoo"


def _code_files(family_module: Path) -> list[Path]:
    files: list[Path] = []
    for name in CODE_FILES:
        p = PACKAGE / name
        files += sorted(p.rglob("*.py")) if p.is_dir() else [p]
    return files + [family_module]


def family_module(method: Any) -> Path:
    """The file of a method's family module (built in or the contributor's)."""
    if method.family_path:
        return Path(method.family_path).resolve()
    return PACKAGE / "methods" / f"{method.family.name}.py"


def network_code_version(method: Any) -> str:
    """sha256 of the code of a method's networks: :func:`code_version` of its family module."""
    return code_version(family_module(method))


def code_version(family_file: Path) -> str:
    """sha256 of the files of :data:`CODE_FILES` and the family module ``family_file``, each by
    path (relative to the package, or the family file's name) and content."""
    h = hashlib.sha256()
    for f in _code_files(family_file):
        rel = f.relative_to(PACKAGE) if f.is_relative_to(PACKAGE) else Path(f.name)
        h.update(str(rel).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def network_key(identity: dict, fingerprint: str, code_version: str) -> str:
    """The key of a trained network: the harness's run folders and the zoo's entries."""
    return conf_hash({"train": identity, "data": fingerprint, "code": code_version})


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


def read_entries(root: Path, dataset: str = "", profile: str = "", strict: bool = True
                 ) -> list[ZooEntry]:
    """Every entry under ``root`` (of one dataset / profile when given), in path order. An
    ``entry.json`` that cannot be read is an error naming it (``strict``), else a warning and
    the entry is left out."""
    base = root / dataset / profile if dataset and profile else root / dataset if dataset else root
    out = []
    for f in sorted(base.rglob("entry.json")) if base.is_dir() else []:
        try:
            try:
                meta = json.loads(f.read_text())
            except (OSError, json.JSONDecodeError) as e:
                raise Corri2pError(f"{f}: cannot be read as a zoo entry: {e}") from e
            if not isinstance(meta, dict) or meta.get("format") != ENTRY_FORMAT:
                raise Corri2pError(f"{f}: not a zoo entry of format {ENTRY_FORMAT}")
        except Corri2pError as e:
            if strict:
                raise
            print(f"warning: {e}; the entry is not used", file=sys.stderr)
            continue
        out.append(ZooEntry(f.parent, meta))
    return out


def _first_differences(a: Any, b: Any, prefix: str = "", limit: int = 3) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b), key=str):
            out += _first_differences(a.get(k), b.get(k), f"{prefix}{k}.", limit - len(out))
            if len(out) >= limit:
                break
        return out
    return [] if a == b else [f"{prefix[:-1]}: {a!r} in the zoo, {b!r} here"]


def verify(entry: ZooEntry, identity: dict, fingerprint: str, code_version: str) -> list[str]:
    """Why ``entry`` does not apply to a network of this training identity, data and code
    (``[]``: it applies). Its ``model.pt`` must also match the entry's sha256."""
    meta, why = entry.meta, []
    if meta.get("config") != identity:
        diffs = _first_differences(meta.get("config"), identity)
        why.append("its config differs (" + "; ".join(diffs) + ")")
    if meta.get("data_fingerprint") != fingerprint:
        why.append("it was trained on other data (data fingerprint "
                   f"{str(meta.get('data_fingerprint'))[:12]}..., here {fingerprint[:12]}...)")
    if meta.get("code_version") != code_version:
        why.append("the network's code changed since it was trained (code version "
                   f"{str(meta.get('code_version'))[:12]}..., now {code_version[:12]}...; "
                   "rebuild with `make zoo`)")
    if not why:
        if not entry.model.is_file():
            why.append(f"{entry.model} is missing")
        elif sha256_file(entry.model) != meta.get("sha256"):
            why.append(f"{entry.model} does not match the entry's sha256 (damaged or replaced)")
    return why


def lookup(root: Path, dataset: str, profile: str, network: str, protocol: str,
           identity: dict, fingerprint: str, code_version: str
           ) -> tuple[ZooEntry | None, str]:
    """The entry of ``network`` under ``protocol`` that applies here, or ``(None, why)``: why
    the zoo's entries of that network do not apply (or that it has none)."""
    key = network_key(identity, fingerprint, code_version)
    folder = root / dataset / profile / f"{network}-{key}"
    candidates = [e for e in read_entries(root, dataset, profile, strict=False)
                  if e.meta.get("network") == network and e.meta.get("protocol") == protocol]
    exact = [e for e in candidates if e.path == folder]
    for e in exact + [e for e in candidates if e.path != folder]:
        why = verify(e, identity, fingerprint, code_version)
        if not why:
            return e, ""
    if not candidates:
        return None, f"the zoo ({root}) has no {network}@{protocol} for {dataset} / {profile}"
    e = (exact or candidates)[0]
    return None, (f"zoo entry {e.path.name} does not apply: "
                  + "; ".join(verify(e, identity, fingerprint, code_version)))


def steps_of(identity: dict, num_train_pairs: int, epochs_done: int) -> int:
    """Optimiser steps of a run: ``epochs_done`` epochs of ``len(loader)`` batches (full batches
    of ``batch_size``), capped at ``max_steps_per_epoch``."""
    per_epoch = num_train_pairs // int(identity["batch_size"])
    cap = int(identity.get("max_steps_per_epoch") or 0)
    return epochs_done * (min(per_epoch, cap) if cap else per_epoch)


def export_entry(root: Path, run_dir: Path, *, dataset: str, profile: str, network: str,
                 protocol: str, family: str, identity: dict, fingerprint: str,
                 code_version: str, steps: int, train_seconds: float | None,
                 command: str) -> ZooEntry:
    """Copy a finished run (``model.pt``, ``log.jsonl``, ``conf.yaml``) into the zoo as an entry
    (written into a temporary folder and renamed, so an interrupted export leaves no entry)."""
    import torch

    key = network_key(identity, fingerprint, code_version)
    dest = root / dataset / profile / f"{network}-{key}"
    tmp = dest.with_name(dest.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for name in ("model.pt", "log.jsonl", "conf.yaml"):
        if not (run_dir / name).is_file():
            shutil.rmtree(tmp)
            raise Corri2pError(f"{run_dir}: no {name}; is the run finished?")
        shutil.copy2(run_dir / name, tmp / name)
    record_checksum(tmp / "model.pt")
    meta = {
        "format": ENTRY_FORMAT, "network": network, "family": family, "protocol": protocol,
        "dataset": dataset, "profile": profile, "config": identity,
        "data_fingerprint": fingerprint, "code_version": code_version, "steps": int(steps),
        "train_seconds": train_seconds, "command": command,
        "sha256": sha256_file(tmp / "model.pt"),
        "size_bytes": (tmp / "model.pt").stat().st_size,
        "trained_on": {"cpu": _cpu_name(), "machine": platform.machine(),
                       "torch": torch.__version__},
        "exported": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    (tmp / "entry.json").write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    if dest.exists():
        shutil.rmtree(dest)
    os.replace(tmp, dest)
    return ZooEntry(dest, meta)


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"
