"""A new user's first hour (issue 26): the documented commands are safe to paste (a run of
some methods adds to a leaderboard and removes nothing), a method's contract is checked
before its network trains, bad values fail in one line naming the key, a leaderboard folder
of one's own gets its page, a rerun that moves no result rewrites no file, and the listing is
readable."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from runcli import REPO, TINY, doc_files, run_cli

from corri2p.errors import Corri2pError


def _accuracy_files(lb: Path) -> dict[str, bytes]:
    """What a row's results are made of: the per-pair CSVs and the tables but Table IV."""
    files = [*sorted((lb / "per_pair").glob("*.csv")), *sorted(lb.glob("table[1235]_*.csv"))]
    return {p.relative_to(lb).as_posix(): p.read_bytes() for p in files}


def _every_file(lb: Path) -> dict[str, bytes]:
    return {p.relative_to(lb).as_posix(): p.read_bytes() for p in sorted(lb.rglob("*"))
            if p.is_file()}


def _run_methods(tmp: Path, lb: Path, data: Path, *methods: str, extra: tuple = ()):
    return run_cli("benchmark/run.py", "--method-dir", str(tmp / "mymethods"), "--methods",
                *methods, "--data", str(data), "--outputs", str(tmp / "outputs"),
                "--leaderboards", str(lb), "jobs=1", "protocols=[corrected]",
                *[f"net.frustum_mlp.{o}" for o in TINY], *[f"net.corri2p.{o}" for o in TINY],
                *extra)


def test_a_run_of_some_methods_adds_to_the_leaderboard(with_my_method, tiny_data, tmp_path):
    tmp, lb0 = with_my_method
    lb = tmp_path / "lb"
    shutil.copytree(lb0, lb)
    before = _accuracy_files(lb)
    # the documented add-a-method command, into a folder that already holds other rows
    proc = _run_methods(tmp, lb, tiny_data, "frustum_mlp_2d")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "kept 1 other rows" in proc.stderr
    after = _accuracy_files(lb)
    assert after["per_pair/corri2p.csv"] == before["per_pair/corri2p.csv"]
    assert set(after) == set(before)  # nothing deleted
    assert list(pd.read_csv(lb / "table1_registration.csv")["method"]) == [
        "CorrI2P", "Frustum MLP (mine)"]
    run = json.loads((lb / "run.json").read_text())
    assert sorted(run["methods"]) == ["corri2p", "frustum_mlp_2d"]
    # the network cached by the first run is announced as reused, not as trained
    assert "using the network trained here before" in proc.stderr
    assert "training it here" not in proc.stderr

    # rows of another max_test_pairs cannot share the tables: refused in one line, unchanged
    refused = _run_methods(tmp, lb, tiny_data, "frustum_mlp_2d", extra=("max_test_pairs=3",))
    assert refused.returncode == 2 and "max_test_pairs=0" in refused.stderr
    assert "replace=true" in refused.stderr and len(refused.stderr.strip().splitlines()) == 1
    assert _accuracy_files(lb) == after

    # removing a row is explicit: benchmark/leaderboard.py remove
    proc = run_cli("benchmark/leaderboard.py", "remove", str(lb), "corri2p")
    assert proc.returncode == 0, proc.stderr
    assert list(pd.read_csv(lb / "table1_registration.csv")["method"]) == [
        "Frustum MLP (mine)"]
    assert not (lb / "per_pair" / "corri2p.csv").exists()
    assert json.loads((lb / "run.json").read_text())["methods"] == ["frustum_mlp_2d"]
    bad = run_cli("benchmark/leaderboard.py", "remove", str(lb), "corri2p_")
    assert bad.returncode == 2 and "no row 'corri2p_'" in bad.stderr
    last = run_cli("benchmark/leaderboard.py", "remove", str(lb), "frustum_mlp_2d")
    assert last.returncode == 2 and "would leave no row" in last.stderr

    # a submission scored on every pair cannot share the tables with a run on the first 3
    from test_extend import _plain_h5py_predictions

    mine = _plain_h5py_predictions(tiny_data / "test.h5", tmp_path / "mine.h5")
    assert run_cli("benchmark/evaluate.py", "--predictions", str(mine), "--data",
                   str(tiny_data), "--submit", str(lb), "--name", "Mine").returncode == 0
    refused = _run_methods(tmp, lb, tiny_data, "frustum_mlp_2d", extra=("max_test_pairs=3",))
    assert refused.returncode == 2 and "mine" in refused.stderr

    # replace=true: a run that removes the others on purpose
    shutil.rmtree(lb)
    shutil.copytree(lb0, lb)
    proc = _run_methods(tmp, lb, tiny_data, "frustum_mlp_2d", extra=("replace=true",))
    assert proc.returncode == 0 and "replace=true: removing" in proc.stderr
    kept = {e for e in json.loads((lb / "results.json").read_text())}
    assert "corri2p" not in kept and "frustum_mlp_2d" in kept


def test_a_rerun_that_moves_no_result_rewrites_no_file(with_my_method, tiny_data, tmp_path):
    tmp, lb0 = with_my_method
    lb = tmp_path / "lb"
    shutil.copytree(lb0, lb)
    before = _every_file(lb)
    # predict again (new timings), same results: every file stays as it was
    proc = _run_methods(tmp, lb, tiny_data, "frustum_mlp_2d", "corri2p",
                        extra=("overwrite_eval=true",))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "recorded timings are kept" in proc.stderr
    assert _every_file(lb) == before
    # timings=update records the new ones (and nothing but timings moves)
    proc = _run_methods(tmp, lb, tiny_data, "frustum_mlp_2d", "corri2p",
                        extra=("overwrite_eval=true", "timings=update"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    new = pd.read_csv(lb / "per_pair" / "corri2p.csv")
    old = pd.read_csv(lb0 / "per_pair" / "corri2p.csv")
    assert not new["time_net_s"].equals(old["time_net_s"])
    cols = [c for c in old if not c.startswith("time_")]
    pd.testing.assert_frame_equal(new[cols], old[cols])


def test_a_short_run_reuses_the_full_predictions(with_my_method, tiny_data, tmp_path):
    tmp, lb0 = with_my_method
    methods = tmp / "outputs" / "synth-kitti" / "cpu" / "methods"
    folders = sorted(p.name for p in methods.iterdir())
    proc = _run_methods(tmp, tmp_path / "lb", tiny_data, "frustum_mlp_2d", "corri2p",
                        extra=("max_test_pairs=3",))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(p.name for p in methods.iterdir()) == folders  # nothing predicted again
    for summary in methods.glob("*/summary.json"):  # the full runs' summaries stay theirs
        assert json.loads(summary.read_text())["n_pairs"] == 6
    pp = pd.read_csv(tmp_path / "lb" / "per_pair" / "corri2p.csv")
    full = pd.read_csv(lb0 / "per_pair" / "corri2p.csv")
    assert len(pp) == 3
    cols = [c for c in full if not c.startswith("time_")]  # (an earlier test re-predicted)
    pd.testing.assert_frame_equal(pp[cols], full[cols].iloc[:3])


def test_a_folder_of_ones_own_gets_its_page(with_my_method, tmp_path):
    _, lb0 = with_my_method
    lb = tmp_path / "mine"
    shutil.copytree(lb0, lb)
    (lb / "index.html").unlink(missing_ok=True)
    proc = run_cli("benchmark/leaderboard.py", "page", str(lb))
    assert proc.returncode == 0, proc.stderr
    page = (lb / "index.html").read_text()
    assert "Frustum MLP (mine)" in page and 'src="fig6_registration_recall.png"' in page
    assert 'href="table1_registration.csv"' in page
    listing = run_cli("benchmark/leaderboard.py", "list", str(lb))
    assert sorted(listing.stdout.splitlines()[1:]) == [
        "corri2p\tmethod\tcorri2p", "frustum_mlp_2d\tmethod\tFrustum MLP (mine)"]


def _family(tmp: Path, name: str, edit: tuple[str, str] | None = None,
            extra_out: str = "") -> Path:
    """The doc's family as a contributor might change it: ``edit`` (old, new) in its code,
    ``extra_out`` added to the network's outputs; returns its folder."""
    files = doc_files(REPO / "docs" / "ADDING_A_METHOD.md")
    code = files["mymethods/frustum_mlp.py"]
    if edit:
        assert edit[0] in code
        code = code.replace(*edit)
    if extra_out:
        old = 'return {"pc_logit": logit, "pc_score": torch.sigmoid(logit)}'
        code = code.replace(old, old[:-1] + ", " + extra_out + "}")
    d = tmp / name
    d.mkdir()
    (d / "frustum_mlp.py").write_text(code)
    (d / "frustum_mlp_2d.yaml").write_text(files["mymethods/frustum_mlp_2d.yaml"])
    return d


def _run_family(d: Path, data: Path, tmp: Path):
    return run_cli("benchmark/run.py", "--method-dir", str(d), "--methods", "frustum_mlp_2d",
                "--data", str(data), "--outputs", str(tmp / "out"), "--leaderboards",
                str(tmp / "lb"), "jobs=1", *[f"net.frustum_mlp.{o}" for o in TINY])


def test_a_pipeline_that_breaks_the_contract_fails_before_training(tiny_data, tmp_path):
    # pc_overlap of the wrong length: one line naming the method, the pair and the field
    d = _family(tmp_path, "bad", ('"pc_overlap": inside.astype(np.uint8)',
                                  '"pc_overlap": inside[:3].astype(np.uint8)'))
    proc = _run_family(d, tiny_data, tmp_path)
    assert proc.returncode == 2, proc.stderr[-2000:]
    line = proc.stderr.strip().splitlines()[-1]
    assert "method frustum_mlp_2d" in line and "field 'pc_overlap'" in line
    assert "(3,)" in line
    assert not list((tmp_path / "out").rglob("model.pt"))  # nothing trained
    assert not list((tmp_path / "out").rglob("checkpoint.pt"))


def test_a_pipeline_without_pc_overlap_works_as_the_format_promises(tiny_data, tmp_path):
    # FORMAT.md: only pair_id and T_est are required; and a network whose output is a view
    # of a parameter is counted by Table IV's FLOP counter
    d = _family(tmp_path, "nooverlap", ('"pc_overlap": inside.astype(np.uint8), ', ""),
                extra_out='"w": self.point[2].weight[0]')
    proc = _run_family(d, tiny_data, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "contract: 1 methods checked" in proc.stderr
    lb = tmp_path / "lb"
    assert "Frustum MLP (mine)" in list(pd.read_csv(lb / "table1_registration.csv")["method"])
    assert "overlap_pc_f2" not in pd.read_csv(lb / "per_pair" / "frustum_mlp_2d.csv")
    attrs = json.loads((lb / "results.json").read_text())["frustum_mlp_2d"]["attrs"]
    assert attrs["gflops"] > 0 and attrs["peak_memory_mb"] > 0  # Table IV's numbers


def test_check_row_names_the_field(tmp_path):
    import numpy as np

    from corri2p.methods.predict import check_row

    good = {"T_est": np.eye(4), "valid": True, "pc_overlap": np.zeros(5, np.uint8)}
    assert check_row(good, 5, None, "m") == ("T_est", "valid", "pc_overlap")
    cases = [({"valid": True}, "field 'T_est' is missing"),
             ({**good, "T_est": np.eye(3)}, "field 'T_est': shape (3, 3)"),
             ({**good, "num_corr": -1}, "field 'num_corr'"),
             ({**good, "pose": np.eye(4)}, "field 'pose' is not a predictions field"),
             ({**good, "corr_uv": np.zeros((2, 2))}, "given without corr_point_index"),
             ({**good, "corr_uv": np.zeros((2, 2)), "corr_point_index": np.array([0, 7])},
              "field 'corr_point_index'"),
             ({"T_est": np.eye(4)}, "field 'pc_overlap' is missing among the fields of its first"),
             ]
    for row, want in cases:
        with pytest.raises(Corri2pError, match=want.replace("(", r"\(").replace(")", r"\)")):
            first = ("T_est", "valid", "pc_overlap") if "first" in want else None
            check_row(row, 5, first, "m")
    with pytest.raises(Corri2pError, match="declared by its pipeline"):
        check_row(good, 5, None, "m", declared=("valid",))
    with pytest.raises(Corri2pError) as e:  # an array where a scalar belongs: one line
        check_row({**good, "num_corr": np.arange(40)}, 5, None, "m")
    assert "\n" not in str(e.value) and "shape (40,) of int64" in str(e.value)
    with pytest.raises(Corri2pError, match="field 'corr_point_index'"):  # indices are integers
        check_row({**good, "corr_point_index": np.zeros(0), "corr_uv": np.zeros((0, 2))}, 5,
                  None, "m")


def test_bad_values_fail_in_one_line_naming_the_key(tmp_path):
    from corri2p.bench.harness import build_bench_conf
    from corri2p.data.presets import load_preset
    from corri2p.methods import load_methods, network_train_conf, select

    for override, want in [("max_test_pairs=-3", "max_test_pairs: -3 is out of range"),
                           ("jobs=one", "jobs: Value 'one'"), ("jobs=0", "jobs: 0 is out"),
                           ("workers=-1", "workers: -1"), ("threads=-2", "threads: -2"),
                           ("jbos=1", "Did you mean: 'jobs'")]:
        with pytest.raises(Corri2pError, match=want) as e:
            build_bench_conf("default", [override])
        assert "\n" not in str(e.value)
    assert build_bench_conf("default", ["max_test_pairs=8"]).max_test_pairs == 8
    assert build_bench_conf("default", ["workers=0"]).workers == 0  # in this process
    from corri2p.bench.harness import plan_benchmark

    with pytest.raises(Corri2pError, match="timings: 'updte' is not one of keep, update"):
        plan_benchmark(build_bench_conf("default", ["timings=updte"]))
    with pytest.raises(Corri2pError, match="resize: 1.5 is out of range"):
        load_preset("kitti-cpu", ["resize=1.5"])
    shipped = load_methods()
    for override, want in [("epochs=0", "epochs: 0"), ("lr=-1", "lr: -1"),
                           ("batch_size=0", "batch_size: 0"), ("val.batch_size=0",
                                                               "val.batch_size: 0")]:
        with pytest.raises(Corri2pError, match=want) as e:
            network_train_conf(shipped["corri2p"], "cpu", overrides=[override])
        assert "method corri2p" in str(e.value)
    with pytest.raises(Corri2pError, match=r"did you mean 'table1'"):
        select(["tabel1"], shipped)
    with pytest.raises(Corri2pError, match=r"did you mean 'corri2p'"):
        select(["corri2pp"], shipped)


def test_a_broken_config_keeps_only_its_own_method_out(tmp_path, capsys):
    from corri2p.methods import load_methods, select

    d = tmp_path / "mine"
    d.mkdir()
    (d / "good.yaml").write_text("family: corri2p\ngroups: [table1]\nlabel: Good\n")
    (d / "broken.yaml").write_text("family: corri2p\noptions: {solver: [unclosed\n")
    (d / "typo.yaml").write_text("family: corri2p\ngroupz: [table1]\n")
    methods = load_methods([d])
    assert "good" in methods and "corri2p" in methods
    assert set(methods.broken) == {"broken", "typo"}
    assert [m.name for m in select(["good"], methods)] == ["good"]
    err = capsys.readouterr().err  # the others are named, with their problem
    assert "warning: method broken left out" in err and "typo.yaml" in err
    with pytest.raises(Corri2pError, match="typo.yaml.*groupz"):
        select(["typo"], methods)
    with pytest.raises(Corri2pError, match="broken.yaml: not a YAML"):
        load_methods([d], strict=True)


def test_the_method_listing_is_short_labelled_and_light():
    import subprocess
    import sys

    proc = run_cli("benchmark/run.py", "--list-methods")
    assert proc.returncode == 0
    lines = proc.stdout.splitlines()
    assert max(map(len, lines)) <= 100
    assert "corri2p: CorrI2P" in lines and "grid_cls_epnp: Grid Cls. + EPnP" in lines
    assert any(line.strip().startswith("options:") for line in lines)
    # it reads the configs only: no family, no torch, no training config of every profile
    code = ("import runpy, sys; sys.argv = ['run.py', '--list-methods']\n"
            "try:\n    runpy.run_path('benchmark/run.py', run_name='__main__')\n"
            "except SystemExit:\n    pass\nprint('torch' in sys.modules, file=sys.stderr)")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                         text=True)
    assert out.stderr.strip().splitlines()[-1] == "False", out.stderr[-2000:]
    from corri2p.methods import config
    from corri2p.train.conf import PROFILES

    assert config.PROFILES == PROFILES  # the listing's copy, which imports no torch


def test_keep_timings_only_when_the_results_are_the_same():
    import numpy as np

    from corri2p.eval.results import Entry, keep_timings
    from corri2p.eval.score import Scores

    def entry(t: float, rte: float) -> Entry:
        pp = pd.DataFrame({"pair_id": ["a", "b"], "rte_m": [rte, 2.0],
                           "time_net_s": [t, t]})
        return Entry("m", "M", "method", ("table1",), "ts",
                     Scores(pp, {"n_pairs": 2, "time_net_s": t, "rte_median": rte},
                            {"c": np.arange(3.0)}), {"size_mb": 1.0})

    old, new = entry(0.5, 1.0), entry(0.7, 1.0)
    kept = keep_timings(new, old)
    assert kept is not None and kept.scores.summary["time_net_s"] == 0.5
    assert list(kept.scores.per_pair["time_net_s"]) == [0.5, 0.5]
    assert keep_timings(entry(0.7, 1.5), old) is None  # a result moved: this run's timings
    # results.json keeps every digit of the summary: a moved digit is a moved result
    assert keep_timings(entry(0.7, 1.0 + 1e-9), old) is None


def test_the_resources_block_is_current_and_measured():
    from corri2p.bench.perf_resources import BEGIN, END, measure_step, resources_block

    perf = REPO / "leaderboards" / "perf"
    block = resources_block(pd.read_csv(perf / "resources.csv"),
                            pd.read_csv(perf / "resources_data.csv"))
    readme = (REPO / "README.md").read_text()
    assert BEGIN + readme.split(BEGIN, 1)[1].split(END, 1)[0] + END == block
    steps = pd.read_csv(perf / "resources.csv")
    paper = steps[(steps["profile"] == "paper") & (steps["network"] == "corri2p")]
    assert sorted(paper["batch"]) == [1, 2, 8, 24]
    assert list(paper.sort_values("batch")["estimated"]) == [False, False, True, True]
    assert paper["memory_mib"].is_monotonic_increasing
    row = measure_step("deepi2p", "cpu", 1, steps=0)
    assert row["memory_mib"] > row["weights_mib"] > 0 and row["cpu_step_s"] > 0


def test_merge_runs_keeps_what_the_kept_rows_used():
    from corri2p.bench.merge import merge_runs
    from corri2p.eval.results import Entry
    from corri2p.eval.score import Scores

    kept = [Entry("b", "B", "method", (), "t", Scores(pd.DataFrame(), {}),
                  info={"networks": {"network": "netb-22"}})]
    prev = {"methods": ["a", "b"], "network_train_seconds": {"neta-11": 1.0, "netb-22": 2.0},
            "networks_from_zoo": ["zoo/x/neta-11", "zoo/x/netb-22"],
            "net_overrides": {"neta": {"epochs": 9}, "netb": {"epochs": 3}},
            "method_overrides": {"a": {"solver": "x"}, "b": {"solver": "y"}}}
    run = {"methods": ["a"], "network_train_seconds": {"neta-33": 4.0},
           "networks_from_zoo": [], "net_overrides": {}, "method_overrides": {}}
    out = merge_runs(prev, run, kept)
    assert out["methods"] == ["a", "b"]  # the order of before
    assert out["network_train_seconds"] == {"netb-22": 2.0, "neta-33": 4.0}
    assert out["networks_from_zoo"] == ["zoo/x/netb-22"]
    # a's earlier overrides are not this run's (it ran a without them); b's stay
    assert out["net_overrides"] == {"netb": {"epochs": 3}}
    assert out["method_overrides"] == {"b": {"solver": "y"}}


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and not p.name.startswith(".corri2p.")}


def test_an_interrupted_generation_is_generated_again_not_prepared_in_part(
        synth_kitti_root, tmp_path, monkeypatch, capsys):
    """A run killed while it generated the synthetic data leaves a root without its last
    sequences' poses: the next run says so and generates it again (the same bytes), instead of
    preparing the frames that were there (a smaller train set and no test set)."""
    from omegaconf import OmegaConf

    from corri2p.bench.harness import BenchConf, prepare_dataset
    from corri2p.synth import incomplete

    assert incomplete(synth_kitti_root) is None
    monkeypatch.setenv("CORRI2P_HOME", str(tmp_path))
    raw = tmp_path / "data" / "raw" / "synth-kitti"
    shutil.copytree(synth_kitti_root, raw)
    whole = _tree(raw)
    # as the kill leaves it: sequence 09 partly written and without its poses
    (raw / "poses" / "09.txt").unlink()
    (raw / "sequences" / "09" / "velodyne" / "000002.bin").unlink()
    assert incomplete(raw) == f"sequence 09: {raw / 'poses' / '09.txt'} is missing"
    conf = OmegaConf.structured(BenchConf(dataset="synth-kitti", synth_size="tiny", workers=1))
    data = prepare_dataset(conf)
    assert "poses/09.txt is missing (an interrupted generation); generating it again" in \
        capsys.readouterr().err
    assert incomplete(raw) is None and _tree(raw) == whole
    counts = json.loads((data / "manifest.json").read_text())["counts"]
    assert counts["train"] > 0 and counts["test"] > 0
    # a poses file cut short (its last line without its newline) is not whole either
    poses = raw / "poses" / "00.txt"
    poses.write_bytes(whole["poses/00.txt"][:-1])
    assert incomplete(raw) == f"sequence 00: {poses} has 2 poses of 3 frames"


def test_a_nuscenes_root_without_its_tables_is_not_whole(synth_nuscenes_root, tmp_path):
    """The nuScenes tables are written last, each whole: one missing marks the root as an
    interrupted generation."""
    from corri2p.synth import incomplete

    assert incomplete(synth_nuscenes_root) is None
    raw = tmp_path / "nus"
    shutil.copytree(synth_nuscenes_root, raw)
    (raw / "v1.0-mini" / "sample_data.json").unlink()
    assert incomplete(raw) == f"{raw / 'v1.0-mini' / 'sample_data.json'} is missing"
    (raw / "synth.json").write_text("{")
    assert incomplete(raw).startswith(f"{raw / 'synth.json'}: cannot be read")


def test_a_raw_root_without_test_frames_is_refused_in_one_line(tmp_path, monkeypatch):
    """A whole root holding none of the test split's sequences gives no test set: the harness
    says so instead of training on it."""
    from omegaconf import OmegaConf

    from corri2p.bench.harness import BenchConf, prepare_dataset
    from corri2p.synth import generate_kitti

    monkeypatch.setenv("CORRI2P_HOME", str(tmp_path))
    raw = generate_kitti(tmp_path / "raw", sequences=["00"], frames=2, size="tiny")
    conf = OmegaConf.structured(BenchConf(dataset="synth-kitti", raw=str(raw), workers=1))
    with pytest.raises(Corri2pError, match="its prep made no test pairs"):
        prepare_dataset(conf)
