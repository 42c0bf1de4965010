"""``--explain KEY`` (benchmark/run.py, benchmark/train.py): a key's value and the layers that
set it, lowest first, derived from the very list that is merged (corri2p.provenance)."""

from __future__ import annotations

import pytest
from runcli import run_cli

from corri2p.provenance import Layer, explain_key, format_explanation, leaf_keys, merge_layers


def _blocks(text: str) -> list[list[str]]:
    """One list of lines per explained variant (blocks are separated by a blank line)."""
    return [b.splitlines() for b in text.strip().split("\n\n")]


def test_explain_key_lists_the_layers_that_set_a_key_lowest_first():
    layers = [Layer("defaults", "a.py", {"lr": 0.001, "model": {"dim": 8}}),
              Layer("preset", "p.yaml", {"model": {"dim": 16}}),
              Layer("command line", "lr=0.01", {"lr": 0.01})]
    assert [(la.name, v) for la, v in explain_key(layers, "lr")] == [
        ("defaults", 0.001), ("command line", 0.01)]
    assert [(la.name, v) for la, v in explain_key(layers, "model.dim")] == [
        ("defaults", 8), ("preset", 16)]
    assert explain_key(layers, "model.other") == []
    text = format_explanation("lr", 0.01, explain_key(layers, "lr"))
    assert text.splitlines()[0] == "lr = 0.01" and "preset" not in text


@pytest.mark.parametrize("name,protocol,profile", [("corri2p", "official", "cpu"),
                                                    ("grid_cls_epnp", "official", "paper"),
                                                    ("corri2p_n10240", "corrected", "paper")])
def test_the_last_layer_that_sets_a_key_gives_its_resolved_value(name, protocol, profile):
    from corri2p.methods import load_methods, network_train_conf, network_train_layers

    m = load_methods()[name].under(protocol)
    layers = network_train_layers(m, profile, "", ["lr=0.01"])
    conf = network_train_conf(m, profile, "", ["lr=0.01"])
    assert merge_layers(layers) == conf
    for key in leaf_keys(conf):
        hits = explain_key(layers, key)
        assert hits, key
        assert hits[-1][1] == conf_value(conf, key), key
    assert explain_key(layers, "lr")[-1][0].name == "overrides"


def conf_value(conf, key):
    from omegaconf import OmegaConf

    value = OmegaConf.select(conf, key)
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value


@pytest.mark.parametrize("preset", ["", "default", "nuscenes", "long-2000", "reference"])
def test_bench_layers_merge_to_the_bench_config(preset):
    from corri2p.bench.explain import explain

    text = explain("jobs", preset, ["jobs=1"], workers=1)  # raises if the layers drifted
    assert text.splitlines()[0] == "jobs = 1"
    assert text.splitlines()[-1].split()[1:] == ["command", "line", "jobs=1", "1"]


def test_run_explains_a_bench_key_with_the_override_last():
    proc = run_cli("benchmark/run.py", "--explain", "jobs", "--jobs", "3", "jobs=1")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "jobs = 1"
    assert [line.split()[1] for line in lines[1:]] == ["BenchConf", "command-line", "command"]
    assert lines[-1].split()[-2:] == ["jobs=1", "1"]


def test_run_explains_a_network_key_per_protocol_with_the_zoo_layer(tmp_path):
    (tmp_path / "zoo.yaml").write_text(
        "datasets:\n  synth-kitti:\n    profiles:\n      cpu:\n"
        "        corri2p@official: {epochs: 7}\n")
    proc = run_cli("benchmark/run.py", "--explain", "net.corri2p.epochs", "--methods",
                   "corri2p", f"zoo={tmp_path}", "net.corri2p.epochs=3")
    assert proc.returncode == 0, proc.stderr
    corrected, official = _blocks(proc.stdout)
    assert corrected[0] == "net.corri2p.epochs (corri2p@corrected) = 3"
    assert official[0] == "net.corri2p.epochs (corri2p@official) = 3"
    assert "zoo" not in "\n".join(corrected)
    layers = [line.split()[1] for line in official if line.startswith("  ") and
              line.split()[0].endswith(".")]
    assert layers == ["TrainConf", "profile", "zoo", "command"]
    assert official[3].split()[-1] == "7"  # the zoo's layer, then the command line's
    assert official[4].split()[-2:] == ["net.corri2p.epochs=3", "3"]


def test_run_explains_a_method_option_per_protocol():
    proc = run_cli("benchmark/run.py", "--explain", "method.corri2p.solver", "--methods",
                   "corri2p", "method.corri2p@official.solver=pnp_default")
    assert proc.returncode == 0, proc.stderr
    corrected, official = _blocks(proc.stdout)
    assert corrected[0] == "method.corri2p.solver = epnp_ransac_paper"
    assert corrected[-1].split()[1:3] == ["options", "corri2p/configs/methods/corri2p.yaml"]
    assert official[0] == "method.corri2p@official.solver = pnp_default"
    assert official[-1].split()[-2:] == ["method.corri2p@official.solver=pnp_default",
                                         "pnp_default"]


def test_train_explains_a_training_key_of_the_network_it_would_train():
    proc = run_cli("benchmark/train.py", "--explain", "batch_size", "--protocol", "official",
                   "--profile", "paper", "batch_size=4")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "batch_size (corri2p@official, paper) = 4"
    assert [line.split()[1] for line in lines[1:]] == [
        "TrainConf", "Family.protocols.official.profiles.paper", "overrides"]
    assert lines[2].split()[-1] == "20" and lines[3].split()[-2:] == ["batch_size=4", "4"]


@pytest.mark.parametrize("script,key,close", [
    ("benchmark/run.py", "jbos", "'jobs'"),
    ("benchmark/run.py", "net.corri2p.lrr", "'lr'"),
    ("benchmark/run.py", "method.corri2p.solvr", "'solver'"),
    ("benchmark/train.py", "lrr", "'lr'")])
def test_an_unknown_key_fails_in_one_line_naming_the_valid_ones(script, key, close):
    proc = run_cli(script, "--explain", key, "--methods", "corri2p") if script.endswith(
        "run.py") else run_cli(script, "--explain", key)
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"did you mean {close}" in lines[0] and "valid:" in lines[0]


@pytest.mark.parametrize("override", ["jobs=[1,", "methods=${foo"])
def test_a_malformed_override_is_one_line(override):
    from corri2p.bench.harness import build_bench_conf
    from corri2p.errors import Corri2pError

    with pytest.raises(Corri2pError, match=r"^bench: "):
        build_bench_conf("", [override])
