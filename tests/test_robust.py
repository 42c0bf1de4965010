"""Derived (corrupted) test sets: each corruption at each severity changes what it claims and
nothing else, severity 0 is the clean pair, a derived set is byte-identical between two runs,
has its own fingerprint, and a predictions file of another set is refused on it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from corri2p.data.pairs import PairFile
from corri2p.errors import Corri2pError, InputError
from corri2p.eval.predictions import checked_test_set
from corri2p.eval.predictions import test_set_fingerprint as fingerprint
from corri2p.filehash import sha256_file
from corri2p.geometry import se3_inverse, transform_points
from corri2p.robust.corruptions import CORRUPTIONS, SEVERITIES, corrupt, rings
from corri2p.robust.derive import derive_test_set, read_derivation

FIELDS = ("pair_id", "image", "K", "points", "intensity", "normals", "T_cam_pc", "source")


@pytest.fixture(scope="module")
def pairs(tiny_data):
    with PairFile(tiny_data / "test.h5") as f:
        return [f[i] for i in range(min(4, len(f)))]


def _same(a, b) -> bool:
    return a == b if isinstance(a, str) else (np.asarray(a).dtype == np.asarray(b).dtype
                                              and np.array_equal(a, b))


def _cam(p):
    return transform_points(p["T_cam_pc"], p["points"].astype(np.float64))


@pytest.mark.parametrize("name", list(CORRUPTIONS))
def test_each_corruption_changes_its_fields_only(pairs, name):
    c = CORRUPTIONS[name]
    for p in pairs:
        clean = corrupt(p, name, 0, seed=0)
        assert all(_same(clean[k], p[k]) for k in FIELDS)  # severity 0: the clean pair
        for s in SEVERITIES:
            q = corrupt(p, name, s, seed=0)
            assert set(q) == set(p)
            for k in FIELDS:
                assert np.asarray(q[k]).shape == np.asarray(p[k]).shape, (name, s, k)
                if k not in c.changes:
                    assert _same(q[k], p[k]), f"{name} s{s} changed {k}"
            assert any(not _same(q[k], p[k]) for k in c.changes), f"{name} s{s} changed nothing"
            again = corrupt(p, name, s, seed=0)  # deterministic for a seed
            assert all(_same(again[k], q[k]) for k in FIELDS)
    if name == "jpeg":  # the only corruption without a random draw
        return
    other = corrupt(pairs[0], name, 2, seed=1)
    assert not all(_same(other[k], corrupt(pairs[0], name, 2, seed=0)[k]) for k in c.changes)


def _rows_of(q, p):
    """Each stored row of q as an index into p's rows (its points, intensity and normals all
    bit-identical), or -1."""
    key = {p["points"][i].tobytes(): i for i in range(len(p["points"]))}
    idx = np.array([key.get(x.tobytes(), -1) for x in q["points"]])
    assert (idx >= 0).all()
    assert np.array_equal(q["intensity"], p["intensity"][idx])
    assert np.array_equal(q["normals"], p["normals"][idx])
    return idx


@pytest.mark.parametrize("name", ["point_drop", "beam_drop", "sector_block"])
def test_dropping_points_keeps_the_others_bit_identical(pairs, name):
    levels = CORRUPTIONS[name].levels
    for p in pairs:
        kept = []
        for s in SEVERITIES:
            q = corrupt(p, name, s, seed=0)
            idx = np.unique(_rows_of(q, p))
            kept.append(len(idx))
            if name == "point_drop":
                assert len(idx) == round(len(np.unique(p["points"], axis=0)) * levels[s - 1])
            if name == "beam_drop":
                assert (rings(_cam(p)[idx], "kitti") % levels[s - 1] == 0).all()
        assert kept[0] > kept[1] > kept[2] > 0  # more severe, fewer points
        nested = [set(_rows_of(corrupt(p, name, s, seed=0), p)) for s in SEVERITIES]
        assert nested[2] <= nested[1] <= nested[0]  # the same draws, stronger


def test_sector_block_removes_one_sector_of_the_view(pairs):
    for p in pairs:
        q = corrupt(p, "sector_block", 3, seed=0)
        X = _cam(p)
        az = np.degrees(np.arctan2(X[:, 0], X[:, 2]))
        gone = np.ones(len(X), bool)
        gone[_rows_of(q, p)] = False
        assert gone.any()
        span = az[gone].max() - az[gone].min()
        assert span <= 90.0 + 1e-6  # one sector of at most the level's width
        inside = (az >= az[gone].min()) & (az <= az[gone].max())
        assert gone[inside].all()  # every point of that sector went


@pytest.mark.parametrize("name", ["translation", "six_dof"])
def test_pose_sets_change_only_the_perturbation(pairs, name):
    levels = CORRUPTIONS[name].levels
    for p in pairs:
        Xc, nc = _cam(p), p["normals"].astype(np.float64) @ p["T_cam_pc"][:3, :3].T
        for s in SEVERITIES:
            q = corrupt(p, name, s, seed=0)
            scale = np.abs(Xc).max() + 30.0
            assert np.abs(_cam(q) - Xc).max() < 4 * np.finfo(np.float32).eps * scale
            nq = q["normals"].astype(np.float64) @ q["T_cam_pc"][:3, :3].T
            assert np.abs(nq - nc).max() < 1e-5
            G = se3_inverse(q["T_cam_pc"])  # X_pc = G X_cam
            if name == "translation":
                assert np.abs(G[[0, 2], 3]).max() <= levels[s - 1] and G[1, 3] == 0
                assert np.allclose(G[1, :3], [0, 1, 0])  # a yaw about camera y only
            else:
                tilt = np.degrees(np.arccos(np.clip(G[1, 1], -1, 1)))  # camera y vs. its image
                assert 0 < tilt <= np.sqrt(2) * levels[s - 1] + 1e-6
                assert np.abs(G[[0, 2], 3]).max() <= 10.0


def test_image_corruptions_keep_the_calibration_and_extrinsic_drift_keeps_the_truth(pairs):
    for p in pairs:
        for name in ("gaussian_noise", "motion_blur", "low_light", "fog", "jpeg"):
            q = corrupt(p, name, 3, seed=0)
            assert _same(q["K"], p["K"]) and _same(q["T_cam_pc"], p["T_cam_pc"])
            assert q["image"].dtype == np.uint8 and not np.array_equal(q["image"], p["image"])
        for s, deg in zip(SEVERITIES, CORRUPTIONS["calib_rotation"].levels):
            q = corrupt(p, "calib_rotation", s, seed=0)
            assert _same(q["T_cam_pc"], p["T_cam_pc"])
            A, B = _cam(p), _cam(q)  # B = R_err A about the camera centre
            assert np.allclose(np.linalg.norm(A, axis=1), np.linalg.norm(B, axis=1),
                               atol=1e-4)
            R, *_ = np.linalg.lstsq(A, B, rcond=None)
            angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
            assert angle == pytest.approx(deg, abs=0.01)


def test_a_derived_set_is_frozen_and_has_its_own_fingerprint(tiny_data, tmp_path):
    a = derive_test_set(tiny_data, "fog", 2, out=tmp_path / "a", progress=False)
    b = derive_test_set(tiny_data, "fog", 2, out=tmp_path / "b", progress=False)
    for f in ("test.h5", "test_poses.csv"):
        assert sha256_file(a / f) == sha256_file(b / f)  # byte-identical between two runs
    d = read_derivation(a / "test.h5")
    assert (d["corruption"], d["severity"], d["family"], d["seed"]) == ("fog", 2, "image", 0)
    clean = fingerprint(tiny_data / "test.h5")
    fog = checked_test_set(a / "test.h5")
    assert fog != clean and read_derivation(tiny_data / "test.h5") is None
    assert json.loads((a / "manifest.json").read_text())["derivation"] == d
    jpeg = derive_test_set(tiny_data, "jpeg", 2, out=tmp_path / "j", progress=False)
    seed1 = derive_test_set(tiny_data, "fog", 2, seed=1, out=tmp_path / "s1", progress=False)
    assert len({fog, checked_test_set(jpeg / "test.h5"),
                checked_test_set(seed1 / "test.h5"), clean}) == 4
    assert (a / "test_poses.csv").read_text().startswith(f"# test_set: {fog}\n")
    # reused as it is; another derivation into the same folder is refused
    mtime = (a / "test.h5").stat().st_mtime_ns
    derive_test_set(tiny_data, "fog", 2, out=a, progress=False)
    assert (a / "test.h5").stat().st_mtime_ns == mtime
    with pytest.raises(Corri2pError, match="holds another derived set"):
        derive_test_set(tiny_data, "jpeg", 2, out=a, progress=False)
    # a changed file is found
    with open(a / "test.h5", "r+b") as fh:
        fh.seek(-10, 2)
        fh.write(b"0123456789")
    with pytest.raises(Corri2pError, match="checksum differs"):
        derive_test_set(tiny_data, "fog", 2, out=a, progress=False)
    derive_test_set(tiny_data, "fog", 2, out=a, overwrite=True, progress=False)
    assert sha256_file(a / "test.h5") == sha256_file(b / "test.h5")
    with pytest.raises(Corri2pError, match="severity must be one of"):
        derive_test_set(tiny_data, "fog", 0, out=tmp_path / "z")
    with pytest.raises(Corri2pError, match="unknown corruption 'rain'"):
        derive_test_set(tiny_data, "rain", 1, out=tmp_path / "z")


def test_predictions_of_the_clean_set_are_refused_on_a_derived_one(tiny_data, tmp_path):
    from corri2p.eval.predictions import write_predictions
    from corri2p.eval.results import submit

    d = derive_test_set(tiny_data, "jpeg", 1, out=tmp_path / "jpeg", progress=False)
    with PairFile(tiny_data / "test.h5") as f:
        rows = [{"pair_id": pid, "T_est": T, "valid": True}
                for pid, T in zip(f.pair_ids, f.field("T_cam_pc")[:])]
    clean = write_predictions(tmp_path / "p.h5", rows,
                              {"test_set": fingerprint(tiny_data / "test.h5")})
    with pytest.raises(InputError, match="made on another test set"):
        submit(tmp_path / "lb", clean, d / "test.h5", "Mine")
    mine = write_predictions(tmp_path / "q.h5", rows,
                             {"test_set": fingerprint(d / "test.h5")})
    entry = submit(tmp_path / "lb", mine, d / "test.h5", "Mine")
    assert entry.scores.summary["paper"]["success_rate"] == 1.0  # the truth is the clean one's


def test_the_robust_run_writes_the_robustness_leaderboard(tiny_data, tmp_path, monkeypatch):
    """benchmark/run.py with `robust`: the clean rows, one folder of scored rows per derived
    set, robustness.csv/md with the resilience rates and the figure; a rerun predicts
    nothing."""
    import pandas as pd
    from runcli import TINY, run_cli

    lb = tmp_path / "lb"
    args = ["benchmark/run.py", "--methods", "corri2p", "grid_cls_epnp", "--data",
            str(tiny_data), "--outputs", str(tmp_path / "outputs"), "--leaderboards", str(lb),
            "jobs=1", "protocols=[corrected]", "robust=[jpeg,beam_drop]",
            "robust_severities=[1,3]", "max_test_pairs=4",
            *[f"net.corri2p.{o}" for o in TINY], *[f"net.deepi2p.{o}" for o in TINY]]
    monkeypatch.setenv("CORRI2P_HOME", str(tmp_path))  # the derived sets: tmp_path/data
    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    sets = sorted(p.name for p in (lb / "robust").iterdir())
    assert sets == ["beam_drop-s1", "beam_drop-s3", "jpeg-s1", "jpeg-s3"]
    for s in sets:
        run = json.loads((lb / "robust" / s / "run.json").read_text())
        assert run["derivation"]["corruption"] == s.split("-")[0]
        assert run["test_set"] != json.loads((lb / "run.json").read_text())["test_set"]
    df = pd.read_csv(lb / "robustness.csv")
    assert len(df) == 2 * 4 and set(df["method id"]) == {"corri2p", "grid_cls_epnp"}
    clean = json.loads((lb / "results.json").read_text())
    for _, r in df.iterrows():
        base = clean[r["method id"]]["summary"]["paper"]["success_rate"]
        assert r["clean succ. rate"] == pytest.approx(base)
        if base > 0:
            assert r["resilience (succ. / clean)"] == pytest.approx(
                r["succ. rate (5 m, 10°)"] / base)
    text = (lb / "robustness.md").read_text()
    assert "lidar mRR" in text and "| clean" in text and (lb / "fig_robustness.png").is_file()
    assert "robustness.md" in (lb / "README.md").read_text()
    again = run_cli(*args)
    assert again.returncode == 0 and "predict " not in again.stderr
    # an outside method is submitted to a derived set as to the clean one
    from corri2p.eval.predictions import write_predictions

    derived = tmp_path / "data" / "derived" / tiny_data.name / "jpeg-s1"
    with PairFile(derived / "test.h5") as f:
        rows = [{"pair_id": pid, "T_est": T, "valid": True}  # the run's first 4 pairs
                for pid, T in zip(f.pair_ids[:4], f.field("T_cam_pc")[:4])]
    pred = write_predictions(tmp_path / "oracle.h5", rows,
                             {"test_set": fingerprint(derived / "test.h5")})
    sub = run_cli("benchmark/evaluate.py", "--predictions", str(pred), "--data", str(derived),
                  "--name", "Oracle", "--submit", str(lb / "robust" / "jpeg-s1"))
    assert sub.returncode == 0, sub.stderr[-2000:]
    df = pd.read_csv(lb / "robustness.csv")
    oracle = df[df["method id"] == "oracle"]
    assert list(oracle["succ. rate (5 m, 10°)"]) == [1.0]  # the parent's table, rewritten
    wrong = run_cli("benchmark/evaluate.py", "--predictions", str(pred), "--data",
                    str(tmp_path / "data" / "derived" / tiny_data.name / "jpeg-s3"), "--name",
                    "Oracle", "--submit", str(lb / "robust" / "jpeg-s3"))
    assert wrong.returncode != 0 and "made on another test set" in wrong.stderr


def _folder(path, rates: dict[str, float], derivation=None, test_set="clean"):
    """A leaderboard folder of rows with the given success rates (100 pairs each)."""
    import pandas as pd

    from corri2p.eval.results import Entry, save_entries, write_run
    from corri2p.eval.score import Scores

    entries = []
    for name, rate in rates.items():
        k = int(round(rate * 100))
        df = pd.DataFrame({"pair_id": [f"p{i}" for i in range(100)],
                           "success_5m_10deg": [1] * k + [0] * (100 - k)})
        summary = {"paper": {"success_rate": rate, "success_rate_ci95": [rate - .1, rate + .1]},
                   "all_pairs": {"accuracy": rate / 2, "accuracy_ci95": [0, rate]},
                   "n_pairs": 100}
        entries.append(Entry(name, name, "method", ("table1",), test_set,
                             Scores(df, summary, {}), info={"evaluation": "corrected"}))
    path.mkdir(parents=True)
    save_entries(path, entries)
    write_run(path, {"test_set": test_set, "protocol": {},
                     **({"derivation": derivation} if derivation else {})})
    return path


def test_resilience_rates_and_their_family_means(tmp_path):
    from corri2p.report.robustness import family_summary, robustness_frame, write_robustness

    lb = _folder(tmp_path / "lb", {"corri2p": 0.8, "grid_cls_epnp": 0.5})
    for name, fam, sev, rates in [("jpeg", "image", 1, (0.6, 0.5)), ("jpeg", "image", 3,
                                  (0.2, 0.25)), ("beam_drop", "lidar", 2, (0.4, 0.0))]:
        _folder(lb / "robust" / f"{name}-s{sev}", dict(zip(["corri2p", "grid_cls_epnp"], rates)),
                {"corruption": name, "family": fam, "severity": sev, "level": "x"},
                test_set=f"{name}{sev}")
    df = robustness_frame(lb)
    rr = {(r["method id"], r["set"]): r["resilience (succ. / clean)"] for _, r in df.iterrows()}
    assert rr[("corri2p", "jpeg-s1")] == pytest.approx(0.75)
    assert rr[("grid_cls_epnp", "beam_drop-s2")] == 0.0
    s = family_summary(df).set_index("method")
    assert s.loc["CorrI2P", "image mRR"] == pytest.approx((0.75 + 0.25) / 2)
    assert s.loc["Grid Cls. + EPnP", "image mRR"] == pytest.approx((1.0 + 0.5) / 2)
    assert s.loc["CorrI2P", "lidar mRR"] == pytest.approx(0.5)
    assert np.isnan(s.loc["CorrI2P", "pose mRR"])  # no pose set: n/a, not 0
    assert s.loc["Grid Cls. + EPnP", "worst set"] == "beam_drop s2"
    written = write_robustness(lb)
    assert [p.name for p in written] == ["robustness.csv", "robustness.md", "fig_robustness.png"]
    md = (lb / "robustness.md").read_text()
    assert "| clean    |              | 0          |" in md
    jpeg1 = next(line for line in md.splitlines() if "| jpeg " in line and "| 1 " in line)
    assert jpeg1.split("|")[5:7] == [" 60.0 %    ", " 50.0 %             "]
    # without derived sets the files go
    import shutil

    shutil.rmtree(lb / "robust")
    assert write_robustness(lb) == [] and not (lb / "robustness.md").exists()
