"""The harness end to end on tiny synthetic KITTI with two methods, and its caches."""

import json
import shutil
import sys
from pathlib import Path

import pandas as pd
import pytest

from corri2p.bench.harness import BenchConf
from corri2p.data import kitti
from corri2p.errors import Corri2pError
from corri2p.report import run_and_report as run_benchmark

pytestmark = pytest.mark.slow  # the harness end to end: make test-slow

TINY = {"epochs": 1, "max_steps_per_epoch": 1, "batch_size": 2, "val": {"every_epochs": 0}}
METHODS = ["corri2p", "grid_cls_epnp"]


@pytest.fixture(scope="module")
def tiny_data(synth_kitti_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench-data") / "prep"
    kitti.prepare(synth_kitti_root, out, preset="kitti-cpu", workers=0,
                  overrides=["num_points=4096"])
    return out


def _conf(tiny_data, tmp, **kw):
    base = dict(methods=METHODS, data=str(tiny_data), outputs=str(tmp / "outputs"),
                leaderboards=str(tmp / "lb"), protocols=["corrected"],  # both: its own test
                net={"corri2p": dict(TINY), "deepi2p": dict(TINY),
                     "corri2p_desc": {"epochs": 3}})  # a network this run never trains
    base.update(kw)
    return BenchConf(**base)


@pytest.fixture(scope="module")
def first_run(tiny_data, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bench")
    lb = run_benchmark(_conf(tiny_data, tmp))
    return tmp, lb


def test_every_table_and_figure(first_run):
    _, lb = first_run
    for name in ("table1_registration", "table2_sampling", "table3_density",
                 "table4_efficiency", "table5_overlap"):
        assert (lb / f"{name}.csv").exists() and (lb / f"{name}.md").exists()
    for fig in ("fig6_registration_recall", "fig7_matching_recall", "fig8_error_histograms",
                "fig9_overlap_examples", "fig10_correspondences"):
        assert (lb / f"{fig}.png").stat().st_size > 1000
    t1 = pd.read_csv(lb / "table1_registration.csv")
    assert list(t1["method"]) == ["CorrI2P", "Grid Cls. + EPnP"]
    for col in ("RTE succ. mean (m)", "RRE succ. std (deg)", "succ. rate (5 m, 10°)",
                "RTE all mean (m)", "RRE all std (deg)", "acc. (2 m, 5°)",
                "RRE geodesic all mean (deg)", "paper RTE mean (m)", "paper RRE std (deg)",
                "dataset", "perturbation", "points", "image", "profile"):
        assert col in t1.columns, col
    assert set(t1["paper RTE mean (m)"]) == {0.74, 1.07}
    assert (t1["pairs"] == 6).all()
    t4 = pd.read_csv(lb / "table4_efficiency.csv")
    assert (t4["network size (MB)"] > 0).all() and (t4["FLOPs (G)"] > 0).all()
    t5 = pd.read_csv(lb / "table5_overlap.csv")
    assert set(zip(t5["side"], t5["method"])) >= {("PC", "CorrI2P"), ("IMG", "CorrI2P")}
    for m in METHODS:
        pp = pd.read_csv(lb / "per_pair" / f"{m}.csv")
        assert len(pp) == 6 and {"rte_m", "rre_deg", "success_2m_5deg"} <= set(pp.columns)
    index = (lb / "README.md").read_text()
    assert "table1_registration.md" in index and "fig6_registration_recall.png" in index
    # the training overrides of the run are stated beside its results, once
    assert index.count("## Overrides of the `cpu` profile") == 1
    assert f"- `net.corri2p`: `{json.dumps(TINY)}`" in index
    run = json.loads((lb / "run.json").read_text())
    assert run["net_overrides"] == {"corri2p": TINY, "deepi2p": TINY}
    assert "corri2p_desc" not in index  # only the overrides of what ran are stated
    assert {k.rsplit("-", 1)[0] for k in run["network_train_seconds"]} == {"corri2p", "deepi2p"}
    assert all(v > 0 for v in run["network_train_seconds"].values())


def test_both_protocols_end_to_end(tiny_data, tmp_path):
    """Each method under both protocols: its own networks (trained under the protocol's
    convention), per-pair files and rows; the paper's numbers beside the official rows."""
    lb = run_benchmark(_conf(tiny_data, tmp_path, protocols=["corrected", "official"]))
    t1 = pd.read_csv(lb / "table1_registration.csv")
    assert list(zip(t1["method"], t1["protocol"])) == [
        ("CorrI2P", "corrected"), ("CorrI2P", "official"), ("Grid Cls. + EPnP", "corrected"),
        ("Grid Cls. + EPnP", "official")]
    assert list(t1["method id"]) == ["corri2p", "corri2p@official", "grid_cls_epnp",
                                     "grid_cls_epnp@official"]
    paper = dict(zip(t1["method id"], t1["paper RTE mean (m)"]))
    assert paper["corri2p@official"] == 0.74 and paper["grid_cls_epnp@official"] == 1.07
    assert pd.isna(paper["corri2p"]) and pd.isna(paper["grid_cls_epnp"])
    # official: a rejected Grid Cls. pose is the identity, an estimate (never "no pose")
    assert int(t1.set_index("method id").loc["grid_cls_epnp@official", "no pose"]) == 0
    for name in ("corri2p@official", "grid_cls_epnp@official"):
        assert len(pd.read_csv(lb / "per_pair" / f"{name}.csv")) == 6
    run = json.loads((lb / "run.json").read_text())
    assert run["protocols"] == ["corrected", "official"]
    assert len(run["network_train_seconds"]) == 4  # each protocol trains its own networks
    results = json.loads((lb / "results.json").read_text())
    assert results["corri2p@official"]["info"]["evaluation"] == "official"
    from corri2p.eval.predictions import read_predictions

    pred = read_predictions(results["corri2p@official"]["predictions"])
    assert pred.attrs["protocol"] == "official"
    options = pred.attrs["options"]  # decoded from its JSON attribute
    assert (json.loads(options) if isinstance(options, str) else options)[
        "cell_convention"] == "corner"
    header = next(line for line in (lb / "table1_registration.md").read_text().splitlines()
                  if line.startswith("| method"))
    assert [c.strip() for c in header.strip("|").split("|")][:2] == ["method", "protocol"]


def _mtimes(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns
            for p in root.rglob("*") if p.name in ("model.pt", "predictions.h5")}


def test_rerun_reuses_every_cache(first_run, tiny_data):
    tmp, _ = first_run
    before = _mtimes(tmp / "outputs" / "synth-kitti" / "cpu")
    assert len(before) == 4  # 2 networks, 2 prediction files
    run_benchmark(_conf(tiny_data, tmp))
    assert _mtimes(tmp / "outputs" / "synth-kitti" / "cpu") == before


def test_config_change_invalidates_exactly_the_affected_caches(first_run, tiny_data):
    tmp, _ = first_run
    before = _mtimes(tmp / "outputs" / "synth-kitti" / "cpu")
    # a solver option of one method: only that method's predictions are recomputed
    run_benchmark(_conf(tiny_data, tmp, method={"grid_cls_epnp": {"min_points": 5}}))
    after = _mtimes(tmp / "outputs" / "synth-kitti" / "cpu")
    new = set(after) - set(before)
    assert len(new) == 1 and next(iter(new)).startswith("methods/grid_cls_epnp-")
    assert all(after[k] == v for k, v in before.items())
    # a training option of one network: it retrains, and the methods using it re-predict
    net = dict(_conf(tiny_data, tmp).net)
    net["corri2p"] = {**TINY, "lr": 0.002}
    run_benchmark(_conf(tiny_data, tmp, net=net))
    later = _mtimes(tmp / "outputs" / "synth-kitti" / "cpu")
    new = set(later) - set(after)
    assert {k.split("/")[0] + "/" + k.split("/")[1].split("-")[0] for k in new} == {
        "networks/corri2p", "methods/corri2p"}
    assert all(later[k] == v for k, v in after.items())
    for k in new:  # the new folders hold their resolved config
        if k.startswith("methods/"):
            assert (tmp / "outputs" / "synth-kitti" / "cpu" / Path(k).parent / "conf.yaml").exists()


def test_bad_arguments_fail_before_any_work(tiny_data, tmp_path):
    """Every mistyped key (bench, network, method, pipeline option, solver option) fails in
    one line naming it, before anything is prepared or trained."""
    import time

    from corri2p.bench.harness import build_bench_conf

    cases = [
        (dict(methods=["no_such_method"]), "unknown method or group 'no_such_method'"),
        (dict(net={"corri2pp": {"epochs": 1}}), "net.corri2pp: unknown network"),
        (dict(net={"corri2p": {"epoch": 1}}), "Key 'epoch' not in"),
        (dict(net={"corri2p": {"val": {"every": 1}}}), "Key 'every' not in"),
        (dict(method={"nope": {"x": 1}}), "method.nope: unknown method"),
        (dict(method={"corri2p": {"img_smpler": "score"}}), "img_smpler"),
        (dict(method={"corri2p": {"solver_conf": {"iteratons": 9}}}), "iteratons"),
        (dict(method={"grid_cls_epnp": {"solver": "pnp_defualt"}}), "pnp_defualt"),
        (dict(dataset="kitty"), "unknown dataset 'kitty'"),
        (dict(profile="gpu"), "unknown profile 'gpu'"),
    ]
    for kw, msg in cases:
        t0 = time.perf_counter()
        with pytest.raises(Corri2pError, match=msg) as e:
            run_benchmark(_conf(tiny_data, tmp_path, **kw))
        assert "\n" not in str(e.value) and time.perf_counter() - t0 < 30, kw
    assert not (tmp_path / "outputs").exists() and not (tmp_path / "lb").exists()
    with pytest.raises(Corri2pError, match="jbos.*valid keys:.*jobs"):
        build_bench_conf(overrides=["jbos=1"])
    with pytest.raises(Corri2pError, match="unknown bench preset 'lnog'"):
        build_bench_conf("lnog")
    with pytest.raises(Corri2pError, match="no test.h5"):
        run_benchmark(_conf(tiny_data, tmp_path, data=str(tmp_path)))


def test_bench_presets_resolve():
    from corri2p.bench.harness import build_bench_conf

    long = build_bench_conf("long-2000")
    assert list(long.methods) == ["table1", "table2"]
    assert long.net.corri2p.epochs == 80 and long.net.deepi2p.lr_step_epochs == 64
    assert long.leaderboards == "leaderboards/synth-kitti-2000steps"
    assert build_bench_conf("long-4000", ["net.corri2p.epochs=9"]).net.corri2p.epochs == 9
    assert build_bench_conf("nuscenes").dataset == "synth-nuscenes"
    assert build_bench_conf().workers == BenchConf().workers  # one source of defaults


def test_networks_take_the_image_size_of_their_data(tmp_path):
    from factories import ATTRS, make_pair

    from corri2p.data.pairs import write_pairs
    from corri2p.methods import load_methods, network_train_conf

    write_pairs(tmp_path / "train.h5", [make_pair(0), make_pair(1)], ATTRS)  # crop 16x32
    shipped = load_methods()
    for name in ("corri2p", "grid_cls_epnp"):
        conf = network_train_conf(shipped[name], "cpu", str(tmp_path))
        assert list(conf.model.image_hw) == [16, 32]
        assert list(network_train_conf(shipped[name], "cpu").model.image_hw) == [80, 256]


def test_run_cli_takes_overrides_written_after_methods(tiny_data, capsys):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmark"))
    import run

    for argv, msg in ((["--methods", "table1", "net.corri2pp.epochs=3"], "unknown network"),
                      (["--methods", "net.corri2p.epochs=3"], "name at least one method")):
        with pytest.raises(SystemExit) as e:
            run.main([*argv, "--data", str(tiny_data)])
        assert e.value.code == 2
        assert msg in capsys.readouterr().err


def test_skipped_frames_are_stated_in_the_card_and_run_json(tiny_data, first_run, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(tiny_data, data)
    manifest = json.loads((data / "manifest.json").read_text())
    manifest["skipped"] = [{"task": "09-000002", "file": "sequences/09/velodyne/000002.bin",
                            "reason": "truncated scan"}]
    (data / "manifest.json").write_text(json.dumps(manifest))
    tmp, _ = first_run
    lb = run_benchmark(_conf(tiny_data, tmp, data=str(data), leaderboards=str(tmp_path / "lb")))
    card = (lb / "README.md").read_text()
    assert "**1 frame(s) skipped by the prep**" in card
    assert "- `sequences/09/velodyne/000002.bin`: truncated scan" in card
    run = json.loads((lb / "run.json").read_text())
    assert run["skipped_frames"]["count"] == 1
    assert "Skipped frames: none." in (first_run[1] / "README.md").read_text()


def test_damaged_caches_are_made_again(first_run, tiny_data, capsys):
    tmp, lb = first_run
    root = tmp / "outputs" / "synth-kitti" / "cpu"
    run_benchmark(_conf(tiny_data, tmp))  # (all cached) the folders of this very config:
    results = json.loads((lb / "results.json").read_text())
    model = root / "networks" / results["corri2p"]["info"]["networks"]["network"] / "model.pt"
    pred = Path(results["grid_cls_epnp"]["predictions"])  # relative to the working directory
    capsys.readouterr()
    model.write_bytes(model.read_bytes()[:-10])  # truncated
    data = bytearray(pred.read_bytes())
    data[len(data) // 2] ^= 0x01  # one flipped bit
    pred.write_bytes(bytes(data))
    before = _mtimes(root)
    run_benchmark(_conf(tiny_data, tmp))
    err = capsys.readouterr().err
    assert "(damaged or replaced); training it again" in err
    assert "predictions.h5: has no checksum record or does not match it; predicting again" in err
    after = _mtimes(root)
    changed = {k.rsplit("-", 1)[0] for k in after if after[k] != before.get(k)}
    # the network, the method using it, the damaged predictions
    assert changed == {"networks/corri2p", "methods/corri2p", "methods/grid_cls_epnp"}
    assert (model.parent / "model.pt.sha256").is_file()


def test_predictions_are_made_again_for_another_model_of_the_same_key(first_run, tiny_data,
                                                                     capsys):
    """The predictions' folder names each network by its key (training identity, data,
    version), which two trainings of one identity share (a zoo entry replaced by one trained
    on another machine): predictions made with another model.pt are made again, those of the
    others are kept; a file from before the records is adopted only if newer than its models."""
    import os

    from corri2p.filehash import record_checksum, sha256_file
    from corri2p.train.checkpoint import atomic_save, load_checkpoint

    tmp, lb = first_run
    root = tmp / "outputs" / "synth-kitti" / "cpu"
    run_benchmark(_conf(tiny_data, tmp))  # (all cached) the folders of this very config
    results = json.loads((lb / "results.json").read_text())
    model = root / "networks" / results["corri2p"]["info"]["networks"]["network"] / "model.pt"
    pred = Path(results["corri2p"]["predictions"])
    record = pred.with_name("networks.json")
    assert json.loads(record.read_text()) == {"network": sha256_file(model)}
    assert json.loads(Path(results["grid_cls_epnp"]["predictions"]).with_name(
        "networks.json").read_text()) == {"network": sha256_file(root / "networks" / results[
            "grid_cls_epnp"]["info"]["networks"]["network"] / "model.pt")}
    original, first = model.read_bytes(), pred.read_bytes()
    ckpt = load_checkpoint(model)
    name = next(k for k, v in ckpt["model"].items() if v.is_floating_point())
    ckpt["model"][name] = ckpt["model"][name] + 0.5  # another training of the same identity
    atomic_save(ckpt, model)
    record_checksum(model)
    before = _mtimes(root)
    capsys.readouterr()
    run_benchmark(_conf(tiny_data, tmp))
    err = capsys.readouterr().err
    assert "predicted with other networks: network (" in err and "predicting again" in err
    after = _mtimes(root)
    assert {k for k in after if after[k] != before[k]} == {str(pred.relative_to(root))}
    assert json.loads(record.read_text()) == {"network": sha256_file(model)}
    assert pred.read_bytes() != first
    # the original model back, and the predictions' record gone (a file from before records)
    model.write_bytes(original)
    record_checksum(model)
    run_benchmark(_conf(tiny_data, tmp))  # predicted again with it: the record says another
    record.unlink()
    mid = _mtimes(root)
    run_benchmark(_conf(tiny_data, tmp))  # newer than its model: adopted, and recorded
    assert _mtimes(root) == mid and json.loads(record.read_text()) == {
        "network": sha256_file(model)}
    record.unlink()
    stamp = pred.stat().st_mtime_ns + 10**9
    os.utime(model, ns=(stamp, stamp))  # a model written after the predictions
    capsys.readouterr()
    run_benchmark(_conf(tiny_data, tmp))
    assert "has no record of its networks and a network's model.pt is newer" in (
        capsys.readouterr().err)
    assert _mtimes(root)[str(pred.relative_to(root))] != mid[str(pred.relative_to(root))]


def test_zoo_entry_is_used_on_fresh_data_and_refused_when_stale(first_run, tmp_path, capsys,
                                                                 monkeypatch):
    """A network exported into a zoo is used instead of training (no network folder, the row
    says `zoo`) on tiny KITTI generated and prepared afresh; with another network version
    (an intended change: its version bumped) the run refuses it, says why, and trains."""
    from omegaconf import OmegaConf

    from corri2p.bench import netzoo
    from corri2p.bench.netzoo import data_fingerprint, export_entry
    from corri2p.synth import generate_kitti
    from corri2p.train import train_identity

    tmp, lb = first_run
    results = json.loads((lb / "results.json").read_text())
    run = tmp / "outputs" / "synth-kitti" / "cpu" / "networks" / results["corri2p"]["info"][
        "networks"]["network"]
    identity = train_identity(OmegaConf.load(run / "conf.yaml"))
    fresh = tmp_path / "prep"
    kitti.prepare(generate_kitti(tmp_path / "raw", size="tiny", seed=0), fresh,
                  preset="kitti-cpu", workers=0, overrides=["num_points=4096"])
    zoo = tmp_path / "zoo"
    export_entry(zoo, run, dataset="synth-kitti", profile="cpu", network="corri2p",
                 protocol="corrected", family="corri2p", identity=identity,
                 fingerprint=data_fingerprint(fresh),
                 behaviour=json.loads((run / "behaviour.json").read_text()), steps=1,
                 train_seconds=None,
                 command="python benchmark/zoo.py build")

    def bench(out: str):
        capsys.readouterr()
        lb2 = run_benchmark(_conf(fresh, tmp_path, outputs=str(tmp_path / out),
                                  leaderboards=str(tmp_path / f"lb-{out}"), zoo=str(zoo)))
        nets = {p.name.rsplit("-", 1)[0]
                for p in (tmp_path / out / "synth-kitti" / "cpu" / "networks").iterdir()}
        res = json.loads((lb2 / "results.json").read_text())
        return nets, res, pd.read_csv(lb2 / "table1_registration.csv"), capsys.readouterr().err

    nets, res, t1, err = bench("a")
    assert nets == {"deepi2p"}  # corri2p came from the zoo
    assert res["corri2p"]["info"]["network_source"] == {"network": "zoo"}
    assert res["grid_cls_epnp"]["info"]["network_source"] == {"network": "trained here"}
    assert list(t1["network"]) == ["zoo, 1 steps", "trained here, 1 steps"]
    assert "zoo: deepi2p@corrected: the zoo" in err and "has no deepi2p@corrected" in err
    monkeypatch.setattr(netzoo, "CORE_VERSION", netzoo.CORE_VERSION + 1)
    nets, res, t1, err = bench("b")
    assert nets == {"corri2p", "deepi2p"}
    assert "zoo: corri2p@corrected: zoo entry" in err and "its network version is 1.1" in err
    assert res["corri2p"]["info"]["network_source"] == {"network": "trained here"}


def test_build_zoo_trains_exports_and_resumes(tiny_data, tmp_path, monkeypatch):
    """`make zoo` on a zoo whose spec names a tiny bench preset: it trains what the zoo lacks
    at the zoo's budget and exports it; a rerun trains nothing; a finished run without an entry
    (an export that was interrupted) is only exported; the harness then uses the entries."""
    import yaml

    from corri2p.bench.netzoo import read_entries
    from corri2p.bench.zoo_build import build_zoo, check_zoo

    monkeypatch.setenv("CORRI2P_HOME", str(tmp_path))
    net = {"corri2p": {k: v for k, v in TINY.items() if k != "epochs"}}  # the zoo sets epochs
    preset = tmp_path / "tiny.yaml"
    preset.write_text(yaml.safe_dump({"methods": ["corri2p"], "data": str(tiny_data),
                                      "protocols": ["corrected"], "net": net}))
    zoo = tmp_path / "zoo"
    zoo.mkdir()
    (zoo / "zoo.yaml").write_text(yaml.safe_dump({"datasets": {"synth-kitti": {
        "bench": str(preset), "profiles": {"cpu": {"corri2p@corrected": {"epochs": 2}}}}}}))
    lines = build_zoo(zoo, jobs=1)
    assert any("to train" in line for line in lines)
    (entry,) = read_entries(zoo)
    assert entry.meta["steps"] == 2 and entry.meta["config"]["epochs"] == 2
    assert build_zoo(zoo, jobs=1, dry_run=True) == [
        f"synth-kitti/cpu/corri2p@corrected: in the zoo ({entry.path.name})"]
    shutil.copytree(entry.path, tmp_path / "kept")
    shutil.rmtree(entry.path)  # as if the export had been interrupted
    lines = build_zoo(zoo, jobs=1)
    assert any("trained (" in line and "exporting" in line for line in lines)
    assert [e.path.name for e in read_entries(zoo)] == [entry.path.name]
    lines, ok = check_zoo(zoo)
    assert ok and lines[0].endswith("current (its code unchanged)")
    # a longer budget in the spec: the new entry supersedes the old one, which is removed
    (zoo / "zoo.yaml").write_text(yaml.safe_dump({"datasets": {"synth-kitti": {
        "bench": str(preset), "profiles": {"cpu": {"corri2p@corrected": {"epochs": 3}}}}}}))
    # nothing is superseded before the new entry exists
    assert not any("would remove" in line for line in build_zoo(zoo, jobs=1, dry_run=True))
    lines = build_zoo(zoo, jobs=1)
    (longer,) = read_entries(zoo)
    assert longer.meta["steps"] == 3 and longer.path != entry.path and not entry.path.exists()
    assert any(f"removed {entry.path.name} (2 steps), superseded by {longer.path.name}" in line
               for line in lines)
    shutil.rmtree(longer.path)
    shutil.copytree(tmp_path / "kept", entry.path)  # the 2-step entry, for the harness below
    (zoo / "zoo.yaml").write_text(yaml.safe_dump({"datasets": {"synth-kitti": {
        "bench": str(preset), "profiles": {"cpu": {"corri2p@corrected": {"epochs": 2}}}}}}))
    lb = run_benchmark(BenchConf(methods=["corri2p"], data=str(tiny_data),
                                 protocols=["corrected"], net=net, zoo=str(zoo),
                                 leaderboards=str(tmp_path / "lb")))
    res = json.loads((lb / "results.json").read_text())
    assert res["corri2p"]["info"]["network_source"] == {"network": "zoo"}
    assert res["corri2p"]["info"]["train_steps"] == {"network": 2}
