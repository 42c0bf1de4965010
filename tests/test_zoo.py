"""The network zoo: an entry applies only when its config, data fingerprint and network
version match and the code here reproduces its recorded behaviour (its probes): a refactor
keeps it, a change of what the network computes or how it trains makes it stale."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from omegaconf import OmegaConf

from corri2p.bench import netzoo
from corri2p.bench.netprobe import compare, probe_network
from corri2p.bench.netzoo import (
    NetworkCode,
    behaviour_record,
    export_entry,
    lookup,
    network_key,
    read_entries,
    reproduces,
    source_digest,
    steps_of,
    zoo_layer,
    zoo_spec,
)
from corri2p.errors import Corri2pError
from corri2p.methods import load_method
from corri2p.settings import outputs_dir
from corri2p.train import build_train_conf, train, train_identity
from corri2p.train.synthetic import write_synthetic_pairs

REPO = Path(__file__).resolve().parents[1]
TINY = ["model.image_hw=[64,96]", "model.image_encoder.layers=[1,1,1,1]",
        "model.image_encoder.width=8", "model.point_encoder.num_node_a=16",
        "model.point_encoder.num_node_b=16", "model.point_encoder.k_ab=8",
        "model.point_encoder.channels=[8,32,64]", "model.fusion.hidden=32",
        "model.feature_dim=16", "loss.num_samples=64", "num_points=1024", "progress=false",
        "threads=1", "num_workers=0", "epochs=1", "max_steps_per_epoch=2", "batch_size=2",
        "val.every_epochs=0"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny CorrI2P network trained on generated pairs, and its zoo entry."""
    base = tmp_path_factory.mktemp("zoo")
    (base / "pairs").mkdir()
    write_synthetic_pairs(base / "pairs" / "train.h5", 4, (72, 104), 2048, seed=0,
                          crop_hw=(64, 96))
    write_synthetic_pairs(base / "pairs" / "test.h5", 2, (72, 104), 2048, seed=1,
                          split="test", crop_hw=(64, 96))
    method = load_method(REPO / "corri2p" / "configs" / "methods" / "corri2p.yaml")
    conf = build_train_conf(method.family, "cpu",
                            overrides=[f"data={base / 'pairs'}", f"out={base / 'run'}", *TINY])
    run = train(conf, method.family)
    identity, code = train_identity(conf), NetworkCode.of(method)
    record = behaviour_record(code.version, code.digest,
                              probe_network(run / "model.pt", conf, code.family))
    entry = export_entry(base / "zoo", run, dataset="unit", profile="cpu", network="corri2p",
                         protocol="corrected", family="corri2p", identity=identity,
                         fingerprint="f" * 64, behaviour=record,
                         steps=steps_of(identity, 4, 1), train_seconds=1.0,
                         command="python benchmark/zoo.py build --dataset unit")
    return base / "zoo", entry, identity, code


def _lookup(root, identity, fingerprint, code, memo=None):
    return lookup(root, "unit", "cpu", "corri2p", "corrected", identity, fingerprint, code, memo)


def _edited(code: NetworkCode, tmp_path: Path, **changes) -> NetworkCode:
    """``code`` after an edit of its source (a docstring of geometry.py in a copy of the
    package: another source digest) and, with ``changes``, of its family (what it builds,
    its loss)."""
    pkg = tmp_path / "corri2p"
    if not pkg.exists():
        shutil.copytree(netzoo.PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__"))
        geometry = pkg / "geometry.py"
        text = geometry.read_text()
        geometry.write_text(text.replace('"""', '"""An edited docstring.  ', 1) + "\n\n")
    digest = source_digest(pkg / "methods" / "corri2p.py", pkg)
    assert digest != code.digest
    return NetworkCode(dataclasses.replace(code.family, **changes), code.version, digest)


def test_entry_records_what_it_is(trained):
    root, entry, identity, code = trained
    meta = json.loads((entry.path / "entry.json").read_text())
    assert meta["config"] == identity and meta["version"] == code.version == "1.1"
    assert meta["source_digest"] == code.digest
    assert meta["data_fingerprint"] == "f" * 64 and meta["steps"] == 2
    probes = meta["probes"]
    assert {"img_feat", "pc_feat", "img_score", "pc_score"} <= set(probes["forward"])
    assert len(probes["training"]["loss"]) == 3 and all(v > 0 for v in probes["training"]["loss"])
    assert probes["training"]["lr"] == [1.0]  # one epoch at a constant lr
    assert meta["command"].startswith("python benchmark/zoo.py build")
    assert meta["sha256"] == netzoo.sha256_file(entry.model)
    assert {p.name for p in entry.path.iterdir()} >= {"model.pt", "log.jsonl", "conf.yaml",
                                                      "entry.json", "model.pt.sha256"}
    conf = yaml.safe_load((entry.path / "conf.yaml").read_text())
    assert not set(conf) & {"data", "out"} and conf["lr"] == identity["lr"]  # no machine paths
    assert entry.path.name == f"corri2p-{network_key(identity, 'f' * 64, code.version)}"
    assert [e.path for e in read_entries(root)] == [entry.path]


def test_other_data_names_the_part_of_the_fingerprint_that_differs():
    train, test = "a" * 64, "b" * 64
    why = netzoo._fingerprint_difference(f"{train}:{test}", f"{train}:{'c' * 64}")
    assert why == f"its test set {'b' * 12}... in the zoo, {'c' * 12}... here"
    why = netzoo._fingerprint_difference(f"{train}:{test}", f"{'d' * 64}:{'c' * 64}")
    assert why.startswith(f"its train.h5 {'a' * 12}...") and "; its test set" in why
    assert "data fingerprint" in netzoo._fingerprint_difference("f" * 64, "e" * 64)


def test_entry_applies_only_when_config_data_and_version_match(trained):
    root, entry, identity, code = trained
    found, why = _lookup(root, identity, "f" * 64, code)
    assert found is not None and found.path == entry.path and why == ""
    other = json.loads(json.dumps(identity))
    other["lr"] = identity["lr"] * 2
    found, why = _lookup(root, other, "f" * 64, code)
    assert found is None and "config differs (lr:" in why
    found, why = _lookup(root, identity, "e" * 64, code)
    assert found is None and "trained on other data" in why
    bumped = dataclasses.replace(code, version="1.2")
    found, why = _lookup(root, identity, "f" * 64, bumped)
    assert found is None and "network version is 1.1, the code's 1.2" in why
    assert "make zoo" in why
    found, why = lookup(root, "unit", "cpu", "corri2p", "official", identity, "f" * 64, code)
    assert found is None and "has no corri2p@official" in why


def test_a_refactor_keeps_the_entry(trained, tmp_path, capsys):
    """A docstring and whitespace edit changes the source digest but not what the network
    computes: its probes reproduce, the entry applies, and the verdict is remembered."""
    root, entry, identity, code = trained
    edited = _edited(code, tmp_path)
    memo = tmp_path / "memo"
    found, why = _lookup(root, identity, "f" * 64, edited, memo)
    assert found is not None and why == ""
    assert "its probes reproduce it" in capsys.readouterr().err
    assert len(list(memo.iterdir())) == 1
    found, why = _lookup(root, identity, "f" * 64, edited, memo)  # remembered: no probe
    assert found is not None and "probes" not in capsys.readouterr().err


@pytest.mark.parametrize("change", ["init", "loss weight", "augmentation", "forward"])
def test_a_change_of_behaviour_makes_the_entry_stale(trained, tmp_path, monkeypatch, change):
    """A changed initialisation, loss weight or augmentation moves the training probe; a
    changed forward moves the forward probe; the entry then does not apply, saying which
    probe moved."""
    root, entry, identity, code = trained
    family = code.family
    if change == "init":
        def build(conf):
            model = family.build(conf)
            with torch.no_grad():
                next(model.parameters()).mul_(1.5)
            return model
        edited = _edited(code, tmp_path, build=build)
    elif change == "loss weight":
        def loss(out, batch, conf, gen):
            value, parts = family.loss(out, batch, conf, gen)
            return value * 1.01, parts
        edited = _edited(code, tmp_path, loss=loss)
    elif change == "augmentation":
        from corri2p.train import trainer

        monkeypatch.setattr(trainer, "color_jitter",
                            lambda img, gen, *a: (img * 0.9).clamp(0, 1))
        edited = _edited(code, tmp_path)
    else:
        def build(conf):
            model = family.build(conf)
            forward = model.forward
            model.forward = lambda batch, generator=None: {
                k: v * 1.001 if torch.is_tensor(v) and v.is_floating_point() else v
                for k, v in forward(batch, generator=generator).items()}
            return model
        edited = _edited(code, tmp_path, build=build)
    found, why = _lookup(root, identity, "f" * 64, edited)
    assert found is None and "does not reproduce it" in why
    probe = "forward probe" if change == "forward" else "training probe: 'loss' moved"
    assert probe in why, why


def test_probes_run_on_the_fixed_code_paths(trained, monkeypatch):
    """The test session runs the probes' code paths (tests/conftest.py), so it probes in this
    process; a process that does not is given a child that does, with the same result (on an
    AVX-512 CPU a child on the native paths would differ in the training probe)."""
    from corri2p.bench import netprobe

    root, entry, identity, code = trained
    assert netprobe._in_probe_isa()
    assert set(netprobe.PROBE_ISA_ENV.items()) <= set(os.environ.items())
    conf = OmegaConf.create(identity)
    here = probe_network(entry.model, conf, code.family)
    monkeypatch.setattr(netprobe, "_in_probe_isa", lambda: False)
    for key in netprobe.PROBE_ISA_ENV:  # the child must get them from probe_network itself
        monkeypatch.delenv(key)
    calls = []
    run = subprocess.run

    def spy(cmd, **kw):
        calls.append((cmd, kw["env"]))
        return run(cmd, **kw)

    monkeypatch.setattr(netprobe.subprocess, "run", spy)
    assert probe_network(entry.model, conf, code.family) == here
    (cmd, env), = calls
    assert cmd[1:3] == ["-m", "corri2p.bench.netprobe"]
    assert all(env[k] == v for k, v in netprobe.PROBE_ISA_ENV.items())
    with pytest.raises(Corri2pError, match=r"missing\.pt: probing it failed \(exit 1\)"):
        probe_network(root / "missing.pt", conf, code.family)
    # a family that load_family did not import (here: a copy) is probed in this process
    assert netprobe._family_source(dataclasses.replace(code.family)) is None
    assert netprobe._family_source(code.family) == ("corri2p", "")
    capability = run([sys.executable, "-c", "import torch; "
                      "print(torch.backends.cpu.get_cpu_capability())"],
                     env={**os.environ, **netprobe.PROBE_ISA_ENV}, capture_output=True,
                     text=True, check=True).stdout.strip()
    assert capability in ("AVX2", "DEFAULT", "NO AVX")  # the variable still reaches torch


def test_reprobe_records_the_probes_of_entries_this_code_trained(trained, tmp_path):
    from corri2p.bench.zoo_build import reprobe_zoo

    root, entry, identity, code = trained
    zoo = tmp_path / "zoo"
    shutil.copytree(root, zoo)
    (e,) = read_entries(zoo)
    meta = json.loads((e.path / "entry.json").read_text())
    true = meta["probes"]
    assert reprobe_zoo(zoo) == [f"{e.path.relative_to(zoo)}: its probes are the recorded ones"]
    moved = json.loads(json.dumps(true))
    moved["training"]["loss"][-1] *= 1.01
    netzoo.write_entry(e.path, {**meta, "probes": moved})
    (line,) = reprobe_zoo(zoo, ["unit"])
    assert "probes recorded again (before: training probe: 'loss' moved" in line
    assert json.loads((e.path / "entry.json").read_text())["probes"] == true
    netzoo.write_entry(e.path, {**meta, "probes": moved, "source_digest": "0" * 64})
    (line,) = reprobe_zoo(zoo)
    assert "left as it is (trained by other code than this" in line
    assert json.loads((e.path / "entry.json").read_text())["probes"] == moved
    assert reprobe_zoo(zoo, ["other"]) == []


def test_probes_compare_by_tolerance():
    nan = float("nan")
    then = {"format": 1, "forward": {"x": [4.0, 1.0, 1.0, 1.0, 0.5]},
            "training": {"loss": [2.0, 1.9]}}
    assert compare(then, then) == []
    near = {"format": 1, "forward": {"x": [4.0, 1.0 + 1e-6, 1.0, 1.0, 0.5]},
            "training": {"loss": [2.0, 1.9 + 1e-5]}}
    assert compare(then, near) == []
    far = {"format": 1, "forward": {"x": [4.0, 1.01, 1.0, 1.0, 0.5], "y": [1.0]},
           "training": {"loss": [2.0, 1.8]}}
    why = compare(then, far)
    assert any("'y' is new" in w for w in why) and any("'x' moved" in w for w in why)
    assert any("'loss' moved" in w for w in why)
    gone_wrong = {"format": 1, "forward": {"x": [4.0, nan, nan, nan, nan]},
                  "training": {"loss": [nan, nan]}}
    assert len(compare(then, gone_wrong)) == 2  # a NaN never agrees with a number
    assert compare(gone_wrong, gone_wrong) == []


def test_damaged_entry_is_refused(trained, tmp_path, capsys):
    root, entry, identity, code = trained
    copy = tmp_path / "zoo"
    shutil.copytree(root, copy)
    model = copy / entry.path.relative_to(root) / "model.pt"
    data = bytearray(model.read_bytes())
    data[len(data) // 2] ^= 0xFF
    model.write_bytes(bytes(data))
    found, why = _lookup(copy, identity, "f" * 64, code)
    assert found is None and "does not match the entry's sha256" in why
    # an unreadable entry.json: the run goes on without it, saying so; `check` fails on it
    (model.parent / "entry.json").write_text("{not json")
    found, why = _lookup(copy, identity, "f" * 64, code)
    assert found is None and "has no corri2p@corrected" in why
    assert "cannot be read as a zoo entry" in capsys.readouterr().err
    with pytest.raises(Corri2pError, match="cannot be read as a zoo entry"):
        read_entries(copy)


def test_an_entry_in_the_wrong_folder_is_refused(trained, tmp_path, capsys):
    """An entry copied into another entry's folder, or under another network's name, is not
    found by its name: the run warns and goes on without it, `check` fails naming it."""
    root, entry, identity, code = trained
    copy = tmp_path / "zoo"
    shutil.copytree(root, copy)
    home = copy / entry.path.relative_to(root)
    nested = home / entry.path.name
    shutil.copytree(home, nested)  # `cp -r` onto an existing folder
    with pytest.raises(Corri2pError, match=rf"must lie in unit/cpu/{entry.path.name}/ of the zoo "
                       rf"\(.*\), not in unit/cpu/{entry.path.name}/{entry.path.name}/"):
        read_entries(copy)
    found, _ = _lookup(copy, identity, "f" * 64, code)
    assert found is not None and found.path == home  # the entry in its place still applies
    assert "renamed or copied into the wrong folder" in capsys.readouterr().err
    shutil.rmtree(nested)
    for name in ("other_net-" + home.name.rsplit("-", 1)[1], "corri2p-0123456789"):
        moved = home.with_name(name)  # another network's name; another key
        home.rename(moved)
        with pytest.raises(Corri2pError, match=f"must lie in unit/cpu/{entry.path.name}/"):
            read_entries(copy)
        found, why = _lookup(copy, identity, "f" * 64, code)
        assert found is None and "has no corri2p@corrected" in why
        moved.rename(home)
    assert [e.path for e in read_entries(copy)] == [home]


def test_source_digest_follows_the_network_code(tmp_path):
    """The source digest covers the network's code (here: a copy of the package), not the
    pipelines'."""
    family = netzoo.PACKAGE / "methods" / "corri2p.py"
    before = source_digest(family)
    pkg = tmp_path / "corri2p"
    shutil.copytree(netzoo.PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    copy = pkg / "methods" / "corri2p.py"
    assert source_digest(copy, pkg) == before
    (pkg / "methods" / "pipelines.py").write_text("# not network code\n")
    assert source_digest(copy, pkg) == before
    losses = pkg / "losses.py"
    losses.write_text(losses.read_text() + "\n# an edit\n")
    assert source_digest(copy, pkg) != before


def test_spec_layers_and_bad_spec(tmp_path):
    spec = zoo_spec(REPO / "zoo")
    for net, protocol in (("corri2p", "corrected"), ("corri2p", "official"),
                          ("deepi2p", "corrected"), ("deepi2p", "official"),
                          ("corri2p_desc", "corrected")):  # Tables I and II: >= 4000 steps
        assert zoo_layer(spec, "synth-kitti", "cpu", net, protocol)["epochs"] * 25 >= 4000
        if net != "corri2p_desc":  # synthetic nuScenes' Table I networks, too
            assert zoo_layer(spec, "synth-nuscenes", "cpu", net, protocol)["epochs"] * 25 >= 4000
    for net in ("corri2p_n5120", "corri2p_n10240", "corri2p_n20480", "corri2p_n40960",
                "corri2p_noattn"):  # Table III, Fig. 7a
        assert zoo_layer(spec, "synth-kitti", "cpu", net, "corrected")["epochs"] * 25 >= 4000
    assert zoo_layer(spec, "synth-kitti", "cpu", "no_such_network", "corrected") == {}
    (tmp_path / "zoo.yaml").write_text("datasets: [1, 2]\n")
    with pytest.raises(Corri2pError, match="zoo.yaml: expected a mapping"):
        zoo_spec(tmp_path)
    (tmp_path / "zoo.yaml").write_text("datasets: {a: [\n")
    with pytest.raises(Corri2pError, match="not valid YAML"):
        zoo_spec(tmp_path)


def test_shipped_zoo_is_current():
    """Every shipped entry is of this format, matches its sha256 and the network version here,
    and the code here reproduces its recorded behaviour (at once while the source digest is
    the recorded one; by its probes otherwise): a change of what a network computes without
    a version bump and `make zoo` fails here."""
    entries = read_entries(REPO / "zoo")
    assert entries, "the zoo ships no network"
    codes: dict[str, NetworkCode] = {}
    stale = []
    for e in entries:
        code = codes.setdefault(e.meta["family"], NetworkCode.builtin(e.meta["family"]))
        why = netzoo.verify(e, e.meta["config"], e.meta["data_fingerprint"], code.version)
        why = why or reproduces(e.meta, e.model, e.meta["config"], code, outputs_dir() / "probes")
        if why:
            stale.append(f"{e.path.name}: {'; '.join(why)}")
        assert e.meta["steps"] > 0 and e.meta["command"].startswith("python benchmark/zoo.py")
        conf = yaml.safe_load((e.path / "conf.yaml").read_text())
        assert not set(conf) & {"data", "out"}, f"{e.path}: conf.yaml holds machine paths"
    assert not stale, ("stale zoo entries (rebuild with `make zoo`): " + ", ".join(stale))


def test_shipped_entries_are_the_networks_the_code_asks_for(tmp_path):
    """Every shipped entry's config is the training identity today's code computes for its
    network under the zoo's layer (on a data folder of the entry's kind and image size), so
    `make bench` finds each one rather than training it: a change of a network's config (a new
    switch not listed in NEUTRAL_KEYS, a moved default) fails here."""
    from factories import ATTRS, make_pair

    from corri2p.bench.harness import build_bench_conf
    from corri2p.bench.netcache import zoo_train_conf
    from corri2p.data.pairs import write_pairs
    from corri2p.methods import load_methods

    spec = zoo_spec(REPO / "zoo")
    methods = load_methods()
    kinds = {"synth-kitti": "kitti", "synth-nuscenes": "nuscenes"}
    checked = 0
    for e in read_entries(REPO / "zoo"):
        meta = e.meta
        ds = spec["datasets"][meta["dataset"]]
        conf = build_bench_conf(ds.get("bench", "default"), [])
        data = tmp_path / meta["dataset"]
        if not data.is_dir():
            data.mkdir()
            hw = list(meta["config"]["model"]["image_hw"])
            write_pairs(data / "train.h5", [make_pair(0)],
                        {**ATTRS, "crop_hw": hw,
                         "preset_params": {"dataset": kinds[meta["dataset"]]}})
        found = [(m, role) for m in methods.values() for role in m.networks()
                 if m.network_name(role) == meta["network"]
                 and meta["protocol"] in m.conf.protocols]
        assert found, f"{e.path.name}: no shipped method trains {meta['network']}"
        m, role = found[0]
        tconf = zoo_train_conf(spec, conf, m.under(meta["protocol"]), role, str(data), {})
        ident = train_identity(tconf)
        assert ident == meta["config"], (e.path.name, netzoo._first_differences(
            meta["config"], ident))
        checked += 1
    assert checked == len(read_entries(REPO / "zoo"))
