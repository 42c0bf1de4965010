"""Build and check the network zoo (``make zoo``, ``benchmark/zoo.py``).

:func:`build_zoo` trains, for each dataset of the zoo's spec (``zoo/zoo.yaml``), every network
its bench preset needs at the zoo's budget, in the harness's own cache
(``outputs/<dataset>/<profile>/networks/<name>-<key>/``, the same key), and exports each finished
run as a zoo entry. It is resumable: an entry that applies is skipped, a finished run is only
exported, and an interrupted run resumes from its last epoch's checkpoint.
"""

from __future__ import annotations

import shlex
import shutil
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from ..errors import Corri2pError
from ..settings import outputs_dir
from ..train import train_identity
from .netzoo import (
    PACKAGE,
    code_version,
    export_entry,
    lookup,
    network_code_version,
    network_key,
    read_entries,
    verify,
    zoo_root,
    zoo_spec,
)

__all__ = ["ZooItem", "zoo_items", "build_zoo", "check_zoo"]


@dataclass
class ZooItem:
    """One network the zoo should hold."""

    dataset: str
    profile: str
    network: str
    protocol: str
    method: Any
    tconf: Any
    fingerprint: str
    code_version: str
    data: Path

    @property
    def label(self) -> str:
        return f"{self.dataset}/{self.profile}/{self.network}@{self.protocol}"

    @property
    def key(self) -> str:
        return network_key(train_identity(self.tconf), self.fingerprint, self.code_version)


def zoo_items(root: Path, datasets: Sequence[str] = (), overrides: Sequence[str] = ()
              ) -> list[ZooItem]:
    """The networks of the zoo's spec, each with the training config the zoo gives it (data
    generated and prepared first where missing)."""
    from .harness import (
        _data_fingerprint,
        _layer,
        build_bench_conf,
        plan_benchmark,
        prepare_dataset,
        zoo_train_conf,
    )

    spec = zoo_spec(root)
    if not spec.get("datasets"):
        raise Corri2pError(f"{root / 'zoo.yaml'}: names no dataset")
    unknown = sorted(set(datasets) - set(spec["datasets"]))
    if unknown:
        raise Corri2pError(f"dataset {unknown[0]!r} is not in {root / 'zoo.yaml'}; it has: "
                           f"{', '.join(spec['datasets'])}")
    items: list[ZooItem] = []
    for dataset, ds in spec["datasets"].items():
        if datasets and dataset not in datasets:
            continue
        conf = build_bench_conf(ds.get("bench", "default"), list(overrides))
        if conf.dataset != dataset:
            raise Corri2pError(f"{root / 'zoo.yaml'}: {dataset}: bench preset "
                               f"{ds.get('bench')!r} runs dataset {conf.dataset!r}")
        plan = plan_benchmark(conf)
        data = prepare_dataset(conf)
        fingerprint = _data_fingerprint(data)
        seen: set[str] = set()
        for m in plan.methods:
            for role in m.networks():
                name = m.network_name(role)
                tconf = zoo_train_conf(spec, conf, m, role, str(data), _layer(conf.net, name))
                item = ZooItem(dataset, conf.profile, name, m.protocol, m, tconf, fingerprint,
                               network_code_version(m), data)
                if item.key not in seen:
                    seen.add(item.key)
                    items.append(item)
    return items


def _command(item: ZooItem) -> str:
    return f"python benchmark/zoo.py build --dataset {shlex.quote(item.dataset)}"


def build_zoo(root: Path | str = "", datasets: Sequence[str] = (), jobs: int = 2,
              overrides: Sequence[str] = (), dry_run: bool = False) -> list[str]:
    """Train what the zoo lacks and export it (module doc); returns one line per network."""
    from tqdm import tqdm

    from .harness import (
        _reusable_model,
        _run_folder,
        _run_jobs,
        _train_job,
        _train_seconds,
        _train_steps,
    )

    root = zoo_root(root)
    items = zoo_items(root, datasets, overrides)
    lines, todo = [], []
    current: dict[tuple, Path] = {}  # (dataset, profile, network, protocol) -> current entry
    for item in items:
        entry, _ = lookup(root, item.dataset, item.profile, item.network, item.protocol,
                          train_identity(item.tconf), item.fingerprint, item.code_version)
        run_dir = _run_folder(outputs_dir() / item.dataset / item.profile / "networks",
                              item.network, item.key)
        if entry is not None:
            current[_slot(item)] = entry.path
            lines.append(f"{item.label}: in the zoo ({entry.path.name})")
        elif (run_dir / "model.pt").is_file() and _reusable_model(run_dir):
            lines.append(f"{item.label}: trained ({run_dir}); exporting")
            todo.append((item, run_dir, False))
        else:
            lines.append(f"{item.label}: to train ({run_dir})"
                         + (", resuming" if (run_dir / "checkpoint.pt").is_file() else ""))
            todo.append((item, run_dir, True))
    if dry_run:
        return lines + _prune(root, current, dry_run=True)
    jobs_ = []
    for item, run_dir, train in todo:
        if not train:
            continue
        run_dir.parent.mkdir(parents=True, exist_ok=True)
        if run_dir.exists() and not (run_dir / "checkpoint.pt").is_file():
            shutil.rmtree(run_dir)
        jobs_.append((f"train {item.label}", (item.method.ref(), OmegaConf.merge(
            item.tconf, {"out": str(run_dir), "resume": run_dir.exists(),
                         "progress": jobs <= 1}))))
    bar = tqdm(total=len(jobs_), desc="zoo", unit="network", dynamic_ncols=True,
               file=sys.stderr, disable=None)
    _run_jobs(_train_job, jobs_, jobs, bar)
    bar.close()
    for item, run_dir, _ in todo:
        steps = _train_steps(item.tconf, run_dir, item.data)
        if not steps:
            raise Corri2pError(f"{run_dir}: its training log or {item.tconf.train_file} cannot "
                               "be read, so its steps are unknown; not exported")
        entry = export_entry(root, run_dir, dataset=item.dataset, profile=item.profile,
                             network=item.network, protocol=item.protocol,
                             family=item.method.family.name,
                             identity=train_identity(item.tconf),
                             fingerprint=item.fingerprint, code_version=item.code_version,
                             steps=steps,
                             train_seconds=_train_seconds(run_dir), command=_command(item))
        current[_slot(item)] = entry.path
        lines.append(f"{item.label}: exported {entry.path} ({entry.meta['steps']} steps)")
    return lines + _prune(root, current)


def _slot(item: ZooItem) -> tuple[str, str, str, str]:
    return item.dataset, item.profile, item.network, item.protocol


def _prune(root: Path, current: dict[tuple, Path], dry_run: bool = False) -> list[str]:
    """Remove the entries that a current entry of the same network supersedes (one trained with
    another config, on other data or by other code); ``current``: the current entry of each
    (dataset, profile, network, protocol) built here, found or just exported (a network
    without one keeps its old entries). One line per entry removed."""
    lines = []
    for e in read_entries(root):
        m = e.meta
        now = current.get((m.get("dataset"), m.get("profile"), m.get("network"),
                           m.get("protocol")))
        if now is not None and now != e.path:
            if not dry_run:
                shutil.rmtree(e.path)
            lines.append(f"{m['dataset']}/{m['profile']}/{m['network']}@{m['protocol']}: "
                         f"{'would remove' if dry_run else 'removed'} {e.path.name} "
                         f"({m.get('steps')} steps), superseded by {now.name}")
    return lines


def check_zoo(root: Path | str = "", datasets: Sequence[str] = ()) -> tuple[list[str], bool]:
    """Each entry of the zoo against the code and (where prepared) the data here: one line per
    entry and per network of the spec without one; ``ok`` is False when an entry is stale."""
    root = zoo_root(root)
    lines, ok = [], True
    for e in read_entries(root):
        if datasets and e.meta.get("dataset") not in datasets:
            continue
        family = e.meta.get("family", "")
        if not (PACKAGE / "methods" / f"{family}.py").is_file():
            raise Corri2pError(f"{e.path / 'entry.json'}: family {family!r} is not built in (the "
                               "zoo ships built-in families' networks only)")
        code = code_version(PACKAGE / "methods" / f"{family}.py")
        why = verify(e, e.meta["config"], e.meta["data_fingerprint"], code)
        ok &= not why
        size = e.meta.get("size_bytes", 0) / 1e6
        lines.append(f"{e.path.relative_to(root)}: {e.meta['steps']} steps, {size:.1f} MB: "
                     + ("; ".join(why) if why else "current"))
    return lines, ok
