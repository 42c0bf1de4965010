"""Build and check the network zoo (``make zoo``, ``benchmark/zoo.py``).

:func:`build_zoo` trains, for each dataset of the zoo's spec (``zoo/zoo.yaml``), every network
its bench preset needs at the zoo's budget, in the harness's own cache
(``outputs/<dataset>/<profile>/networks/<name>-<key>/``, the same key), and exports each finished
run as a zoo entry. It is resumable: an entry that applies is skipped, a finished run is only
exported, and an interrupted run resumes from its last epoch's checkpoint.
"""

from __future__ import annotations

import json
import shlex
import shutil
import sys
from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from omegaconf import OmegaConf

from ..errors import Corri2pError
from ..locks import folder_lock
from ..logs import get_logger
from ..settings import outputs_dir
from ..train import train_identity
from .netcache import (
    NetworkRun,
    reusable_model,
    run_folder,
    train_job,
    train_job_of,
    train_seconds,
    train_steps,
)
from .netzoo import (
    ENTRY_FORMAT,
    PACKAGE,
    NetworkCode,
    behaviour_record,
    data_fingerprint,
    export_entry,
    lookup,
    network_key,
    portable_conf,
    read_entries,
    reproduces,
    verify,
    write_entry,
    zoo_root,
    zoo_spec,
)
from .scheduler import Job, run_jobs, stage_line

if TYPE_CHECKING:
    from ..methods.config import Method

__all__ = ["ZooItem", "zoo_items", "build_zoo", "check_zoo", "migrate_zoo"]

log = get_logger(__name__)


@dataclass
class ZooItem:
    """One network the zoo should hold."""

    dataset: str
    profile: str
    network: str
    protocol: str
    method: Method
    tconf: Any
    fingerprint: str
    code: NetworkCode
    data: Path

    @property
    def label(self) -> str:
        return f"{self.dataset}/{self.profile}/{self.network}@{self.protocol}"

    @property
    def key(self) -> str:
        return network_key(train_identity(self.tconf), self.fingerprint, self.code.version)


def zoo_items(root: Path, datasets: Sequence[str] = (), overrides: Sequence[str] = ()
              ) -> list[ZooItem]:
    """The networks of the zoo's spec, each with the training config the zoo gives it (data
    generated and prepared first where missing)."""
    from .harness import _layer, build_bench_conf, plan_benchmark, prepare_dataset, zoo_train_conf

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
        fingerprint = data_fingerprint(data)
        seen: set[str] = set()
        for m in plan.methods:
            for role in m.networks():
                name = m.network_name(role)
                tconf = zoo_train_conf(spec, conf, m, role, str(data), _layer(conf.net, name))
                item = ZooItem(dataset, conf.profile, name, m.protocol, m, tconf, fingerprint,
                               NetworkCode.of(m), data)
                if item.key not in seen:
                    seen.add(item.key)
                    items.append(item)
    return items


def _command(item: ZooItem) -> str:
    return f"python benchmark/zoo.py build --dataset {shlex.quote(item.dataset)}"


def build_zoo(root: Path | str = "", datasets: Sequence[str] = (), jobs: int = 2,
              overrides: Sequence[str] = (), dry_run: bool = False) -> list[str]:
    """Train what the zoo lacks and export it (module doc); returns one line per network."""
    root = zoo_root(root)
    items = zoo_items(root, datasets, overrides)
    if dry_run:
        return _build(root, items, jobs, dry_run)
    # one writer at a time (corri2p.locks): the bench output roots it trains into (and the
    # zoo itself while it exports and prunes)
    with ExitStack() as held:
        for out_root in sorted({outputs_dir() / i.dataset / i.profile for i in items}):
            held.enter_context(folder_lock(out_root, "building the zoo"))
        return _build(root, items, jobs, dry_run)


def _build(root: Path, items: list[ZooItem], jobs: int, dry_run: bool) -> list[str]:
    from tqdm import tqdm

    lines, todo = [], []
    current: dict[tuple, Path] = {}  # (dataset, profile, network, protocol) -> current entry
    for item in items:
        entry, _ = lookup(root, item.dataset, item.profile, item.network, item.protocol,
                          train_identity(item.tconf), item.fingerprint, item.code,
                          outputs_dir() / "probes")
        run_dir = run_folder(outputs_dir() / item.dataset / item.profile / "networks",
                             item.network, item.key)
        net = NetworkRun(run_dir, item.key, item.tconf, item.method, item.label)
        if entry is not None:
            current[_slot(item)] = entry.path
            lines.append(f"{item.label}: in the zoo ({entry.path.name})")
        elif (run_dir / "model.pt").is_file() and reusable_model(net, outputs_dir() / "probes"):
            lines.append(f"{item.label}: trained ({run_dir}); exporting")
            todo.append((item, net, False))
        else:
            lines.append(f"{item.label}: to train ({run_dir})"
                         + (", resuming" if (run_dir / "checkpoint.pt").is_file() else ""))
            todo.append((item, net, True))
    if dry_run:
        return lines + _prune(root, current, dry_run=True)
    conf = OmegaConf.create({"overwrite": False, "device": "cpu", "jobs": jobs})
    jobs_ = [Job(f"train {item.label}", train_job_of(net, conf)) for item, net, train in todo
             if train]
    bar = tqdm(total=len(jobs_), desc="zoo", unit="network", dynamic_ncols=True,
               file=sys.stderr, disable=None)
    run_jobs(train_job, jobs_, jobs, bar, stage_line(bar))
    bar.close()
    with folder_lock(root, "exporting into the zoo"):
        return _export(root, todo, current, lines)


def _export(root: Path, todo: list[tuple[ZooItem, NetworkRun, bool]],
            current: dict[tuple, Path], lines: list[str]) -> list[str]:
    """Export every trained network of ``todo`` into the zoo, then prune what they
    supersede."""
    for item, net, _ in todo:
        run_dir = net.folder
        steps = train_steps(item.tconf, run_dir, item.data)
        if not steps:
            raise Corri2pError(f"{run_dir}: its training log or {item.tconf.train_file} cannot "
                               "be read, so its steps are unknown; not exported")
        entry = export_entry(root, run_dir, dataset=item.dataset, profile=item.profile,
                             network=item.network, protocol=item.protocol,
                             family=item.method.family.name,
                             identity=train_identity(item.tconf),
                             fingerprint=item.fingerprint,
                             behaviour=json.loads((run_dir / "behaviour.json").read_text()),
                             steps=steps,
                             train_seconds=train_seconds(run_dir), command=_command(item))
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


def _builtin_code(e: Any, memo: dict[str, NetworkCode]) -> NetworkCode:
    family = e.meta.get("family", "")
    if not (PACKAGE / "methods" / f"{family}.py").is_file():
        raise Corri2pError(f"{e.path / 'entry.json'}: family {family!r} is not built in (the "
                           "zoo ships built-in families' networks only)")
    if family not in memo:
        memo[family] = NetworkCode.builtin(family)
    return memo[family]


def check_zoo(root: Path | str = "", datasets: Sequence[str] = (), probe: bool = False,
              record: bool = False, list_only: bool = False) -> tuple[list[str], bool]:
    """:func:`_check_zoo` (below), holding the zoo's lock when it records (it writes)."""
    if not record:
        return _check_zoo(root, datasets, probe, record, list_only)
    with folder_lock(zoo_root(root), "recording source digests"):
        return _check_zoo(root, datasets, probe, record, list_only)


def _check_zoo(root: Path | str = "", datasets: Sequence[str] = (), probe: bool = False,
               record: bool = False, list_only: bool = False) -> tuple[list[str], bool]:
    """Each entry of the zoo against the code here: its network version, its ``model.pt``
    against its sha256, and its recorded behaviour (:func:`corri2p.bench.netzoo.reproduces`;
    ``probe``: recompute its probes even where the code's source digest is the recorded one).
    ``record``: write the code's source digest into each current entry whose probes the
    changed code reproduced, so that later runs need not probe it (commit the entries then).
    ``list_only``: the entries without their behaviour (nothing probed). One line per entry;
    ``ok`` is False when an entry is stale."""
    root = zoo_root(root)
    lines, ok, codes = [], True, {}
    for e in read_entries(root):
        if datasets and e.meta.get("dataset") not in datasets:
            continue
        code = _builtin_code(e, codes)
        why = verify(e, e.meta["config"], e.meta["data_fingerprint"], code.version)
        same = e.meta.get("source_digest") == code.digest
        if list_only:
            why = []
            same, probe = True, False
        elif not why:
            why = reproduces(e.meta, e.model, e.meta["config"], code,
                             None if probe else outputs_dir() / "probes",
                             force=probe)
        ok &= not why
        size = e.meta.get("size_bytes", 0) / 1e6
        state = ("current (" + ("its code unchanged" if same and not probe else
                                "its probes reproduce") + ")")
        if list_only:
            state = f"network version {e.meta.get('version')}"
        if record and not why and not same:
            write_entry(e.path, {**e.meta, "source_digest": code.digest})
            state += "; source digest recorded"
        lines.append(f"{e.path.relative_to(root)}: {e.meta['steps']} steps, {size:.1f} MB: "
                     + ("; ".join(why) if why else state))
    return lines, ok


def reprobe_zoo(root: Path | str = "", datasets: Sequence[str] = ()) -> list[str]:
    """:func:`_reprobe_zoo` (below), holding the zoo's lock (it writes)."""
    with folder_lock(zoo_root(root), "recording probes again"):
        return _reprobe_zoo(root, datasets)


def _reprobe_zoo(root: Path | str = "", datasets: Sequence[str] = ()) -> list[str]:
    """Record again the probes of each entry that the code here trained (its recorded source
    digest is this code's), on the probes' code paths
    (:data:`corri2p.bench.netprobe.PROBE_ISA_ENV`): for an entry probed on its machine's own
    code paths before they were fixed (an AVX-512 machine's training probe is not an AVX2
    machine's). An entry of other code is left as it is, and said so: its probes are the
    only record of what that code computed. One line per entry."""
    from .netprobe import compare, probe_network

    root = zoo_root(root)
    lines, codes = [], {}
    for e in read_entries(root):
        if datasets and e.meta.get("dataset") not in datasets:
            continue
        code = _builtin_code(e, codes)
        name = e.path.relative_to(root)
        why = verify(e, e.meta["config"], e.meta["data_fingerprint"], code.version)
        if why:
            lines.append(f"{name}: left as it is ({'; '.join(why)})")
            continue
        if e.meta.get("source_digest") != code.digest:
            lines.append(f"{name}: left as it is (trained by other code than this: `check` "
                         "compares its probes)")
            continue
        probes = probe_network(e.model, OmegaConf.create(e.meta["config"]), code.family)
        moved = compare(e.meta.get("probes") or {}, probes)
        if not moved and probes == e.meta.get("probes"):
            lines.append(f"{name}: its probes are the recorded ones")
            continue
        write_entry(e.path, {**e.meta, "probes": probes})
        lines.append(f"{name}: probes recorded again"
                     + (f" (before: {moved[0]})" if moved else " (within tolerance before)"))
    return lines


def migrate_zoo(root: Path | str = "", overrides: Sequence[str] = (),
                recorded: dict[str, Any] | None = None) -> list[str]:
    """:func:`_migrate_zoo` (below), holding the zoo's lock."""
    with folder_lock(zoo_root(root), "migrating entries"):
        return _migrate_zoo(root, overrides, recorded)


def _migrate_zoo(root: Path | str = "", overrides: Sequence[str] = (),
                 recorded: dict[str, Any] | None = None) -> list[str]:
    """Give every entry of format 1 (valid by its code's bytes) its recorded behaviour, without
    retraining, on its data (the prepared ``train.h5`` here must be the one it was trained
    on): compute its probes, record its network version, source digest and the data
    fingerprint of today's definition, drop the machine's paths from its ``conf.yaml``, and
    rename its folder to its new key. One line per entry.

    The probes must describe the code that trained it: either this code is that code (its
    recorded code version is this code's source digest), or ``recorded`` holds them (entry
    folder name -> probes, computed by :func:`corri2p.bench.netprobe.probe_network` on a
    checkout of the commit that trained it), and the probes of the code here must agree with
    them (a refactor since then keeps the entry; a change of behaviour refuses it)."""
    from .harness import build_bench_conf, prepare_dataset

    root = zoo_root(root)
    spec = zoo_spec(root)
    lines, codes, data = [], {}, {}
    for e in read_entries(root, formats=(1,)):
        meta = dict(e.meta)
        code = _builtin_code(e, codes)
        then = (recorded or {}).get(e.path.name)
        if then is None and meta.get("code_version") != code.digest:
            raise Corri2pError(f"{e.path}: trained by other code (code version "
                               f"{str(meta.get('code_version'))[:12]}..., here "
                               f"{code.digest[:12]}...): migrate it on the commit that trained "
                               "it, or pass the probes computed there (--probes FILE)")
        ds = meta["dataset"]
        if ds not in data:
            preset = ((spec.get("datasets") or {}).get(ds) or {}).get("bench", "default")
            data[ds] = prepare_dataset(build_bench_conf(preset, list(overrides)))
        sums = json.loads((data[ds] / "manifest.json").read_text())["checksums"]
        if not str(meta["data_fingerprint"]).startswith(sums["train.h5"]):
            raise Corri2pError(f"{e.path}: trained on another train.h5 than {data[ds]}'s "
                               "(on another CPU class? docs/REPRODUCIBILITY.md)")
        from .netprobe import compare, probe_network

        probes = probe_network(e.model, OmegaConf.create(meta["config"]), code.family)
        if then is not None:
            moved = compare(then, probes)
            if moved:
                raise Corri2pError(f"{e.path}: the code here does not reproduce the probes of "
                                   f"the code that trained it ({moved[0]})")
            probes = then
        meta.pop("code_version")
        meta.update(format=ENTRY_FORMAT, data_fingerprint=data_fingerprint(data[ds]),
                    **behaviour_record(code.version, code.digest, probes))
        write_entry(e.path, meta)
        portable_conf(e.path / "conf.yaml", e.path / "conf.yaml")
        key = network_key(meta["config"], meta["data_fingerprint"], code.version)
        dest = e.path.with_name(f"{meta['network']}-{key}")
        if dest != e.path:
            e.path.rename(dest)
        lines.append(f"{e.path.relative_to(root)} -> {dest.name}: probes recorded "
                     f"({len(probes['forward'])} outputs, {len(probes['training']['loss'])} "
                     "training epochs" + (", reproduced by the code here" if then else "")
                     + ")")
    return lines or ["no entry of format 1"]
