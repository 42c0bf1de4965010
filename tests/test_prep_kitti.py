"""KITTI prep on generated synthetic KITTI data (fixture ``synth_kitti_root``, conftest.py)."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from corri2p.data import kitti
from corri2p.data.pairs import PairFile
from corri2p.errors import Corri2pError, InputError
from corri2p.geometry import (
    ground_plane_transform,
    in_image_mask,
    project,
    se3_inverse,
    transform_points,
)

REPO = Path(__file__).resolve().parent.parent
PRESET = "kitti-cpu"
FAST = ["num_points=2048"]


def run_cli(*args, check=True):
    proc = subprocess.run([sys.executable, str(REPO / "prep" / "kitti.py"), *map(str, args)],
                          capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise AssertionError(proc.stderr)
    return proc


@pytest.fixture(scope="module")
def prepared(synth_kitti_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("kitti-prep") / "out"
    kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST)
    return out


def test_outputs_and_manifest(prepared, synth_kitti_root):
    manifest = json.loads((prepared / "manifest.json").read_text())
    n_frames = manifest["num_frames"]
    assert manifest["counts"]["train"] + manifest["counts"]["test"] == 2 * n_frames
    assert manifest["skipped"] == []
    for name in ("train.h5", "test.h5", "test_poses.csv"):
        assert name in manifest["checksums"]
    with PairFile(prepared / "test.h5") as f:
        assert all(pid.startswith("kitti/09/") or pid.startswith("kitti/10/")
                   for pid in f.pair_ids)
        assert f.attrs["split"] == "test" and f.attrs["seed"] == 0
        assert f.attrs["preset"] == "kitti-n2048-80x256-r0.25-v0.2-cpu"
        assert tuple(f.field("image").shape[1:3]) == (80, 256)
        assert f.field("points").shape[1] == 2048
        poses = (prepared / "test_poses.csv").read_text().splitlines()
        assert len(poses) == len(f) + 2  # the test_set line, the header, one row per pair
        first = poses[2].split(",")
        assert first[0] == f.pair_ids[0]
        np.testing.assert_allclose(np.array(first[1:], float).reshape(4, 4),
                                   f.field("T_cam_pc")[0])
    with PairFile(prepared / "train.h5") as f:
        assert tuple(f.field("image").shape[1:3]) == (88, 296)
        assert list(f.attrs["crop_hw"]) == [80, 256]


def test_the_test_set_fingerprint_is_recorded(prepared):
    """The prep records the test set's fingerprint as test.h5's ``test_set`` attribute and as
    the first line of test_poses.csv, both equal to the one computed from its content; the
    CSV still reads with pandas and numpy (``comment="#"``)."""
    import h5py
    import pandas as pd

    from corri2p.eval.predictions import checked_test_set, recorded_test_set
    from corri2p.eval.predictions import test_set_fingerprint as fingerprint

    test = prepared / "test.h5"
    want = fingerprint(test)
    with h5py.File(test, "r") as t:  # docs/FORMAT.md's one-liner
        assert t.attrs["test_set"] == want
    assert recorded_test_set(test) == want == checked_test_set(test)
    csv_path = prepared / "test_poses.csv"
    assert csv_path.read_text().splitlines()[0] == f"# test_set: {want}"
    poses = pd.read_csv(csv_path, comment="#", float_precision="round_trip")
    with PairFile(test) as f:
        assert list(poses["pair_id"]) == f.pair_ids
        np.testing.assert_array_equal(poses.iloc[:, 1:].to_numpy().reshape(-1, 4, 4),
                                      f.field("T_cam_pc")[:])
    T = np.loadtxt(csv_path, delimiter=",", skiprows=2, usecols=range(1, 17))
    assert T.shape == (len(poses), 16)
    manifest = json.loads((prepared / "manifest.json").read_text())
    assert manifest["prep_version"] == 2


def test_transform_is_ground_plane(prepared):
    for split in ("train", "test"):
        with PairFile(prepared / f"{split}.h5") as f:
            T_pc_cam = se3_inverse(f.field("T_cam_pc")[:])
        np.testing.assert_allclose(T_pc_cam[:, :3, 1], np.broadcast_to([0, 1, 0],
                                                                        (len(T_pc_cam), 3)),
                                   atol=1e-12)
        np.testing.assert_allclose(T_pc_cam[:, 1, 3], 0, atol=1e-12)
        assert np.all(np.abs(T_pc_cam[:, [0, 2], 3]) <= 10)
        yaw = np.arctan2(T_pc_cam[:, 0, 2], T_pc_cam[:, 0, 0])
        assert np.ptp(yaw) > 0.5  # drawn, not constant


def test_points_land_on_their_object_pixels(prepared, synth_kitti_root):
    """Project each pair's points with K and T_cam_pc; they must hit pixels of the same object
    in the generator's object-id render of that camera (both cameras)."""
    from corri2p.synth import render_object_ids
    from corri2p.synth.truth import kitti_visible

    checked = {"image_2": 0, "image_3": 0}
    control = None
    with PairFile(prepared / "test.h5") as f:
        for i in range(len(f)):
            p = f[i]
            src = json.loads(p["source"])
            X = transform_points(p["T_cam_pc"], p["points"].astype(float))
            ids_img, ids_pts = render_object_ids(synth_kitti_root, src["sequence"], src["frame"],
                                                 src["camera"], p["K"], p["image"].shape[:2], X)
            uv, z = project(p["K"], X)
            inside = in_image_mask(uv, z, p["image"].shape[1], p["image"].shape[0])
            inside &= kitti_visible(synth_kitti_root, src["sequence"], src["frame"],
                                    src["camera"], X)
            px = np.round(uv[inside]).astype(int)
            assert inside.sum() > 100
            # exact pixel, and (at object edges, where rounding decides) a 3x3 neighbourhood
            exact = ids_img[px[:, 1], px[:, 0]] == ids_pts[inside]
            padded = np.pad(ids_img, 1, mode="edge")
            near = np.zeros_like(exact)
            for dy in (0, 1, 2):
                for dx in (0, 1, 2):
                    near |= padded[px[:, 1] + dy, px[:, 0] + dx] == ids_pts[inside]
            assert exact.mean() > 0.9, (p["pair_id"], exact.mean())
            assert near.mean() > 0.98, (p["pair_id"], near.mean())
            # control below: a transform off by 0.2 rad and 1.5 m must visibly misplace them
            if control is None:
                control = (p, X, ids_img)
            checked[src["camera"]] += 1
    p0, X0, ids0 = control
    T_wrong = p0["T_cam_pc"] @ np.linalg.inv(ground_plane_transform(0.2, 1.5, 0.0))
    Xw = transform_points(T_wrong, p0["points"].astype(float))
    uvw, zw = project(p0["K"], Xw)
    inw = in_image_mask(uvw, zw, p0["image"].shape[1], p0["image"].shape[0])
    pxw = np.round(uvw[inw]).astype(int)
    ids_w = render_object_ids(synth_kitti_root, *_frame(p0), p0["K"], p0["image"].shape[:2],
                              X0)[1]
    assert (ids0[pxw[:, 1], pxw[:, 0]] == ids_w[inw]).mean() < 0.8
    assert checked["image_2"] > 0 and checked["image_3"] > 0


def _frame(p):
    src = json.loads(p["source"])
    return src["sequence"], src["frame"], src["camera"]


def test_same_output_with_one_and_two_workers(prepared, synth_kitti_root, tmp_path):
    out = tmp_path / "w2"
    kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=2, overrides=FAST)
    a = json.loads((prepared / "manifest.json").read_text())["checksums"]
    b = json.loads((out / "manifest.json").read_text())["checksums"]
    assert a == b


def test_shards_merge_to_the_same_output(prepared, synth_kitti_root, tmp_path):
    out = tmp_path / "sharded"
    r0 = kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST,
                       num_shards=2, shard_index=0)
    assert not r0.finished and not (out / "test.h5").exists()
    kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST,
                  num_shards=2, shard_index=1)
    merged = kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST)
    assert merged.finished
    a = json.loads((prepared / "manifest.json").read_text())["checksums"]
    assert json.loads((out / "manifest.json").read_text())["checksums"] == a


def test_refuses_different_output_without_overwrite(prepared, synth_kitti_root, tmp_path):
    out = tmp_path / "o"
    shutil.copytree(prepared, out)
    with pytest.raises(Corri2pError, match="different parameters"):
        kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST, seed=1)
    r = kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST, seed=1,
                      overwrite=True)
    with PairFile(r.out / "test.h5") as f:
        assert f.attrs["seed"] == 1


def test_kill_and_resume_gives_the_same_datasets(prepared, synth_kitti_root, tmp_path):
    out = tmp_path / "killed"
    args = [sys.executable, str(REPO / "prep" / "kitti.py"), "--root", str(synth_kitti_root),
            "--out", str(out), "--preset", PRESET, "--workers", "0", *FAST]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    staging = out / ".staging"
    deadline = time.time() + 120
    while time.time() < deadline and len(list(staging.glob("*.npz"))) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "manifest.json").exists(), "the run finished before it could be killed"
    assert not (out / "test.h5").exists() and not (out / "train.h5").exists()
    proc = run_cli("--root", synth_kitti_root, "--out", out, "--preset", PRESET,
                   "--workers", "0", *FAST)
    assert "resuming" in proc.stderr
    a = json.loads((prepared / "manifest.json").read_text())["checksums"]
    assert json.loads((out / "manifest.json").read_text())["checksums"] == a


def _corrupt_copy(src: Path, dst: Path) -> dict[str, str]:
    """Copy the raw data, grow its first sequence to 9 frames (copies of its frames) and a
    second sequence 01 from it, then break one input per kind; return {file: expected problem}."""
    shutil.copytree(src, dst)
    seqs = sorted(p.name for p in (dst / "sequences").iterdir())
    seq = dst / "sequences" / seqs[0]
    frames = sorted(p.stem for p in (seq / "velodyne").glob("*.bin"))
    for k in range(len(frames), 9):
        for sub, ext in (("velodyne", "bin"), ("image_2", "png"), ("image_3", "png")):
            shutil.copy(seq / sub / f"{frames[k % len(frames)]}.{ext}",
                        seq / sub / f"{k:06d}.{ext}")
    frames = sorted(p.stem for p in (seq / "velodyne").glob("*.bin"))
    if "01" not in seqs:
        shutil.copytree(seq, dst / "sequences" / "01")
    bad = {}
    f = seq / "velodyne" / f"{frames[0]}.bin"
    f.write_bytes(f.read_bytes()[:-6])
    bad[str(f)] = "truncated scan"
    f = seq / "velodyne" / f"{frames[1]}.bin"
    f.write_bytes(b"")
    bad[str(f)] = "empty scan"
    f = seq / "image_2" / f"{frames[2]}.png"
    f.write_bytes(b"\x89PNG not really")
    bad[str(f)] = "cannot read or decode image"
    f = seq / "velodyne" / f"{frames[3]}.bin"
    scan = np.fromfile(f, np.float32).reshape(-1, 4)
    scan[5, 1] = np.nan
    scan.tofile(f)
    bad[str(f)] = "NaN or Inf"
    f = seq / "velodyne" / f"{frames[4]}.bin"
    scan = np.fromfile(f, np.float32).reshape(-1, 4)
    scan[:, 0] = -np.abs(scan[:, 0]) - 5.0  # everything behind the cameras
    scan.tofile(f)
    bad[str(f)] = "no points in front of the camera"
    f = seq / "image_3" / f"{frames[5]}.png"
    f.unlink()
    bad[str(f)] = "missing image"
    calib = dst / "sequences" / "01" / "calib.txt"
    calib.write_text(calib.read_text().replace("Tr:", "Tr: 1.0 oops"))
    bad[str(calib)] = "not a list of numbers"
    return bad


def test_bad_inputs_are_reported_and_the_rest_is_written(synth_kitti_root, tmp_path):
    raw = tmp_path / "raw"
    bad = _corrupt_copy(Path(synth_kitti_root), raw)
    out = tmp_path / "out"
    proc = run_cli("--root", raw, "--out", out, "--preset", PRESET, "--workers", "0", *FAST,
                   check=False)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    reported = {s["file"]: s["reason"] for s in manifest["skipped"]}
    for path, problem in bad.items():
        assert path in reported, (path, reported)
        assert problem in reported[path]
        assert any(path in line and problem in line for line in proc.stderr.splitlines())
    n_bad_frames = len(manifest["skipped"])
    calib_frames = sum(1 for s in manifest["skipped"] if s["file"].endswith("calib.txt"))
    assert calib_frames == 9  # every frame of sequence 01
    assert n_bad_frames == 6 + 9
    assert manifest["counts"]["train"] + manifest["counts"]["test"] == 2 * (
        manifest["num_frames"] - n_bad_frames) > 0
    # --allow-skips accepts the same result with exit status 0
    proc = run_cli("--root", raw, "--out", out, "--preset", PRESET, "--workers", "0", *FAST,
                   "--allow-skips", check=False)
    assert proc.returncode == 0, proc.stderr


def test_not_a_kitti_root(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="not a KITTI odometry layout"):
        kitti.list_tasks(tmp_path / "empty")
    proc = run_cli("--root", tmp_path / "empty", "--out", tmp_path / "o", check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error:") and "Traceback" not in proc.stderr
    root = tmp_path / "lay"
    (root / "sequences" / "00" / "velodyne").mkdir(parents=True)
    with pytest.raises(InputError, match="sequence.s. 42 not present"):
        kitti.list_tasks(root, ["42"])
    with pytest.raises(InputError, match="no velodyne"):
        kitti.list_tasks(root)


def test_calib_matches_pykitti(synth_kitti_root):
    """Our T_cami_velo = T_i Tr reproduces P_i exactly (K [I | t_i] = P_i); pykitti keeps only
    t_x = P[0, 3] / fx of T_i, so it agrees with us to a few millimetres and in rotation."""
    import pykitti

    seq = sorted(p.name for p in (Path(synth_kitti_root) / "sequences").iterdir())[0]
    calib = kitti.read_calib(Path(synth_kitti_root) / "sequences" / seq / "calib.txt")
    ds = pykitti.odometry(str(synth_kitti_root), seq)
    for key, ref, K_ref in (("P2", ds.calib.T_cam2_velo, ds.calib.K_cam2),
                            ("P3", ds.calib.T_cam3_velo, ds.calib.K_cam3)):
        K, T_i = kitti.camera_from_projection(calib[key])
        np.testing.assert_allclose(K @ T_i[:3], calib[key], atol=1e-9)
        T = T_i @ np.vstack([calib["Tr"], [0, 0, 0, 1]])
        np.testing.assert_allclose(T[:3, :3], ref[:3, :3], atol=1e-12)
        np.testing.assert_allclose(T[:3, 3], ref[:3, 3], atol=0.01)
        np.testing.assert_allclose(K, K_ref)
