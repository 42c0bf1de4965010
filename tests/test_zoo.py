"""The network zoo: an entry applies only when its config, data fingerprint and network code
version all match; the shipped zoo is current for the code here."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from corri2p.bench import netzoo
from corri2p.bench.netzoo import (
    export_entry,
    lookup,
    network_code_version,
    network_key,
    read_entries,
    steps_of,
    zoo_layer,
    zoo_spec,
)
from corri2p.errors import Corri2pError
from corri2p.methods import load_method, load_methods
from corri2p.train import build_train_conf, train, train_identity
from corri2p.train.synthetic import write_synthetic_pairs

REPO = Path(__file__).resolve().parents[1]
TINY = ["model.image_hw=[64,96]", "model.image_encoder.layers=[1,1,1,1]",
        "model.image_encoder.width=8", "model.point_encoder.num_node_a=16",
        "model.point_encoder.num_node_b=16", "model.point_encoder.k_ab=8",
        "model.point_encoder.channels=[8,32,64]", "model.fusion.hidden=32",
        "model.feature_dim=16", "loss.num_samples=64", "num_points=0", "progress=false",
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
    identity, code = train_identity(conf), network_code_version(method)
    entry = export_entry(base / "zoo", run, dataset="unit", profile="cpu", network="corri2p",
                         protocol="corrected", family="corri2p", identity=identity,
                         fingerprint="f" * 64, code_version=code,
                         steps=steps_of(identity, 4, 1), train_seconds=1.0,
                         command="python benchmark/zoo.py build --dataset unit")
    return base / "zoo", entry, identity, code


def _lookup(root, identity, fingerprint, code):
    return lookup(root, "unit", "cpu", "corri2p", "corrected", identity, fingerprint, code)


def test_entry_records_what_it_is(trained):
    root, entry, identity, code = trained
    meta = json.loads((entry.path / "entry.json").read_text())
    assert meta["config"] == identity and meta["code_version"] == code
    assert meta["data_fingerprint"] == "f" * 64 and meta["steps"] == 2
    assert meta["command"].startswith("python benchmark/zoo.py build")
    assert meta["sha256"] == netzoo.sha256_file(entry.model)
    assert {p.name for p in entry.path.iterdir()} >= {"model.pt", "log.jsonl", "conf.yaml",
                                                      "entry.json", "model.pt.sha256"}
    assert entry.path.name == f"corri2p-{network_key(identity, 'f' * 64, code)}"
    assert [e.path for e in read_entries(root)] == [entry.path]


def test_entry_applies_only_when_config_data_and_code_match(trained):
    root, entry, identity, code = trained
    found, why = _lookup(root, identity, "f" * 64, code)
    assert found is not None and found.path == entry.path and why == ""
    other = json.loads(json.dumps(identity))
    other["lr"] = identity["lr"] * 2
    found, why = _lookup(root, other, "f" * 64, code)
    assert found is None and "config differs (lr:" in why
    found, why = _lookup(root, identity, "e" * 64, code)
    assert found is None and "trained on other data" in why
    found, why = _lookup(root, identity, "f" * 64, "0" * 64)
    assert found is None and "code changed" in why and "make zoo" in why
    found, why = lookup(root, "unit", "cpu", "corri2p", "official", identity, "f" * 64, code)
    assert found is None and "has no corri2p@official" in why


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


def test_code_version_follows_the_network_code(tmp_path, monkeypatch):
    """Editing a file of the network's code (here: a copy of the package) changes the version;
    the pipelines' code does not."""
    method = load_method(REPO / "corri2p" / "configs" / "methods" / "corri2p.yaml")
    before = network_code_version(method)
    pkg = tmp_path / "corri2p"
    shutil.copytree(netzoo.PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(netzoo, "PACKAGE", pkg)
    same = network_code_version(type("M", (), {"family": method.family, "family_path": ""}))
    assert same == before
    (pkg / "methods" / "pipelines.py").write_text("# not network code\n")
    assert network_code_version(type("M", (), {"family": method.family,
                                               "family_path": ""})) == before
    losses = pkg / "losses.py"
    losses.write_text(losses.read_text() + "\n# an edit\n")
    assert network_code_version(type("M", (), {"family": method.family,
                                               "family_path": ""})) != before


def test_spec_layers_and_bad_spec(tmp_path):
    spec = zoo_spec(REPO / "zoo")
    for net, protocol in (("corri2p", "corrected"), ("corri2p", "official"),
                          ("deepi2p", "corrected"), ("deepi2p", "official"),
                          ("corri2p_desc", "corrected")):  # Tables I and II: >= 4000 steps
        assert zoo_layer(spec, "synth-kitti", "cpu", net, protocol)["epochs"] * 25 >= 4000
        if net != "corri2p_desc":  # synthetic nuScenes' Table I networks, too
            assert zoo_layer(spec, "synth-nuscenes", "cpu", net, protocol)["epochs"] * 25 >= 4000
    assert zoo_layer(spec, "synth-kitti", "cpu", "corri2p_noattn", "corrected") == {}
    (tmp_path / "zoo.yaml").write_text("datasets: [1, 2]\n")
    with pytest.raises(Corri2pError, match="zoo.yaml: expected a mapping"):
        zoo_spec(tmp_path)
    (tmp_path / "zoo.yaml").write_text("datasets: {a: [\n")
    with pytest.raises(Corri2pError, match="not valid YAML"):
        zoo_spec(tmp_path)


def test_shipped_zoo_is_current():
    """Every shipped entry matches the network code here and its sha256: a change to a
    network's code without `make zoo` fails here (and the harness would not use the entry)."""
    entries = read_entries(REPO / "zoo")
    assert entries, "the zoo ships no network"
    families = {m.family.name: m for m in load_methods([]).values()}
    stale = []
    for e in entries:
        code = network_code_version(families[e.meta["family"]])
        assert code == netzoo.code_version(netzoo.PACKAGE / "methods" / f"{e.meta['family']}.py")
        why = netzoo.verify(e, e.meta["config"], e.meta["data_fingerprint"], code)
        if why:
            stale.append(f"{e.path.name}: {'; '.join(why)}")
        assert e.meta["steps"] > 0 and e.meta["command"].startswith("python benchmark/zoo.py")
    assert not stale, ("stale zoo entries (rebuild with `make zoo`): " + ", ".join(stale))
