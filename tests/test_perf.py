"""The benchmark scripts run and write what they promise (tiny sizes; no timing asserted)."""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
import pytest

from corri2p.bench import perf_curve, perf_prep
from corri2p.data import kitti
from corri2p.errors import Corri2pError

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmark"))


@pytest.fixture(scope="module")
def data(synth_kitti_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("perf") / "prepared"
    kitti.prepare(synth_kitti_root, out, preset="kitti-cpu", workers=0)
    return out


def test_prep_step_times(synth_kitti_root):
    steps = perf_prep.step_times(synth_kitti_root, "kitti-cpu", frames=2)
    assert steps["voxels_per_frame"] > 0
    for k in ("voxel", "intensity", "normals_open3d", "knn_scipy", "png_decode"):
        assert steps[k] > 0, k
    assert steps["read_scan"] >= 0


def test_learning_curve_writes_table_and_figure(data, tmp_path):
    out = tmp_path / "lb"
    csv = perf_curve.main(["--data", str(data), "--chunk", "1", "--epochs", "2", "--pairs", "2",
                           "--run", str(tmp_path / "run"), "--out", str(out),
                           "max_steps_per_epoch=2", "batch_size=2"])
    df = pd.read_csv(csv)
    assert list(df.steps) == [2, 4]  # steps, not epochs
    assert {"desc_loss", "r_pair_1cell", "uniform_1cell", "success_5m_10deg",
            "accuracy_2m_5deg"} <= set(df.columns)
    assert (df.pairs == 2).all()
    assert (out / "curve.md").is_file() and (out / "curve.png").stat().st_size > 0
    # a second curve never resumes the finished run (its rows would be mislabelled)
    with pytest.raises(Corri2pError, match="already holds a run"):
        perf_curve.main(["--data", str(data), "--chunk", "1", "--epochs", "2",
                         "--run", str(tmp_path / "run"), "--out", str(out)])
    with pytest.raises(Corri2pError, match="multiple of --chunk"):
        perf_curve.run_curve(data, tmp_path / "other", 2, 3, 2, [])
    with pytest.raises(Corri2pError, match="--pairs must be positive"):
        perf_curve.run_curve(data, tmp_path / "other", 1, 2, 0, [])
    with pytest.raises(Corri2pError, match="epochs=5: set by the curve"):
        perf_curve.run_curve(data, tmp_path / "other", 1, 2, 2, ["epochs=5"])
    # --overwrite clears a training run, never some other folder
    keep = tmp_path / "not-a-run"
    keep.mkdir()
    (keep / "precious.txt").write_text("x")
    with pytest.raises(Corri2pError, match="not a training run"):
        perf_curve.run_curve(data, keep, 1, 2, 2, [], overwrite=True)
    assert (keep / "precious.txt").is_file()


def test_perf_cli_errors_are_one_line(tmp_path, capsys):
    import perf

    with pytest.raises(SystemExit) as e:
        perf.main(["curve", "--epochs", "3", "--chunk", "2", "--data", str(tmp_path)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "multiple of --chunk" in err and "\n" not in err
