"""nuScenes prep on generated synthetic nuScenes data, loaded through the real devkit."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corri2p.data import nuscenes as nus_prep
from corri2p.data.pairs import PairFile
from corri2p.errors import InputError
from corri2p.geometry import in_image_mask, project, se3_inverse, transform_points

REPO = Path(__file__).resolve().parent.parent
PRESET = "nuscenes-cpu"
FAST = ["num_points=2048", "min_points=2000", "min_in_image=300"]


@pytest.fixture(scope="module")
def prepared(synth_nuscenes_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("nus-prep") / "out"
    nus_prep.prepare(synth_nuscenes_root, out, preset=PRESET, workers=0, overrides=FAST)
    return out


def test_split_and_night_filter(prepared):
    from nuscenes.utils import splits

    manifest = json.loads((prepared / "manifest.json").read_text())
    assert manifest["inputs"]["night_scenes"] >= 1
    assert manifest["counts"]["train"] > 0 and manifest["counts"]["test"] > 0
    for split, allowed in (("train", splits.mini_train), ("test", splits.mini_val)):
        with PairFile(prepared / f"{split}.h5") as f:
            assert tuple(f.field("image").shape[1:3]) == (80, 160)
            for i in range(len(f)):
                src = json.loads(f[i]["source"])
                assert src["scene"] in allowed
                assert src["scene"] not in ("scene-1077", "scene-1094", "scene-1100")  # night
                np.testing.assert_array_equal(f[i]["normals"], 0)


def test_every_second_sweep_and_chain_ends(prepared):
    with PairFile(prepared / "train.h5") as f:
        sources = [json.loads(f[i]["source"]) for i in range(len(f))]
    n_sweeps = sorted({s["num_sweeps"] for s in sources})
    assert n_sweeps[-1] == 7  # the sweep and offsets +-4, +-8, +-12
    assert n_sweeps[0] == 4  # at a chain end only one side exists
    index = sorted(s["sweep_index"] for s in sources if s["scene"] == sources[0]["scene"])
    assert index[0] == 0 and set(np.diff(index)) == {2}  # every 2nd sweep of the chain


def test_accumulated_points_land_on_their_object_pixels(prepared, synth_nuscenes_root):
    from nuscenes.nuscenes import NuScenes
    from pyquaternion import Quaternion

    from corri2p.synth import render_object_ids_nuscenes

    nusc = NuScenes("v1.0-mini", str(synth_nuscenes_root), verbose=False)

    def pose(rec):
        T = np.eye(4)
        T[:3, :3] = Quaternion(rec["rotation"]).rotation_matrix
        T[:3, 3] = rec["translation"]
        return T

    with PairFile(prepared / "test.h5") as f:
        for i in range(0, len(f), max(1, len(f) // 4)):
            p = f[i]
            cam_token = p["pair_id"].split("/")[2]
            sd = nusc.get("sample_data", cam_token)
            T_global_cam = pose(nusc.get("ego_pose", sd["ego_pose_token"])) @ pose(
                nusc.get("calibrated_sensor", sd["calibrated_sensor_token"]))
            X = transform_points(p["T_cam_pc"], p["points"].astype(float))
            ids_img, ids_pts = render_object_ids_nuscenes(
                synth_nuscenes_root, json.loads(p["source"])["scene"], T_global_cam, p["K"],
                p["image"].shape[:2], X)
            uv, z = project(p["K"], X)
            inside = in_image_mask(uv, z, p["image"].shape[1], p["image"].shape[0])
            px = np.round(uv[inside]).astype(int)
            padded = np.pad(ids_img, 1, mode="edge")
            near = np.zeros(inside.sum(), bool)
            for dy in (0, 1, 2):
                for dx in (0, 1, 2):
                    near |= padded[px[:, 1] + dy, px[:, 0] + dx] == ids_pts[inside]
            assert inside.sum() > 100
            # no occlusion test here: points seen by the LiDAR from 7 poses may be hidden from
            # the camera, so the bound is looser than KITTI's
            assert near.mean() > 0.85, (p["pair_id"], near.mean())


def test_transform_is_ground_plane(prepared):
    with PairFile(prepared / "test.h5") as f:
        T = se3_inverse(f.field("T_cam_pc")[:])
    np.testing.assert_allclose(T[:, 1, 3], 0, atol=1e-12)
    assert np.all(np.abs(T[:, [0, 2], 3]) <= 10)


def test_workers_do_not_change_the_output(prepared, synth_nuscenes_root, tmp_path):
    out = tmp_path / "w2"
    nus_prep.prepare(synth_nuscenes_root, out, preset=PRESET, workers=2, overrides=FAST)
    a = json.loads((prepared / "manifest.json").read_text())["checksums"]
    assert json.loads((out / "manifest.json").read_text())["checksums"] == a


def test_corrupt_sweep_and_image_are_reported(synth_nuscenes_root, prepared, tmp_path):
    raw = tmp_path / "raw"
    shutil.copytree(synth_nuscenes_root, raw)
    with PairFile(prepared / "train.h5") as f:
        src = json.loads(f[len(f) // 2]["source"])
    sweep = raw / src["lidar"]
    sweep.write_bytes(sweep.read_bytes()[:-7])
    image = raw / src["image"]
    image.write_bytes(b"garbage")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, str(REPO / "prep" / "nuscenes.py"), "--root", str(raw),
                           "--out", str(out), "--preset", PRESET, "--workers", "0", *FAST],
                          capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    reasons = {s["file"]: s["reason"] for s in manifest["skipped"]}
    assert "corrupt LiDAR sweep" in reasons[str(sweep)]
    assert "cannot read or decode image" in reasons[str(image)]
    assert f"{sweep}: corrupt LiDAR sweep" in proc.stderr
    good = json.loads((prepared / "manifest.json").read_text())["counts"]
    assert 0 < manifest["counts"]["train"] < good["train"]
    assert manifest["counts"]["test"] == good["test"]


def test_missing_or_broken_tables(synth_nuscenes_root, tmp_path):
    raw = tmp_path / "raw"
    shutil.copytree(synth_nuscenes_root / "v1.0-mini", raw / "v1.0-mini")
    (raw / "v1.0-mini" / "ego_pose.json").unlink()
    with pytest.raises(InputError, match=r"ego_pose\.json: missing nuScenes table"):
        nus_prep.load_nuscenes(raw, "v1.0-mini")
    (raw / "v1.0-mini" / "ego_pose.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        nus_prep.load_nuscenes(raw, "v1.0-mini")
    with pytest.raises(InputError, match="no such nuScenes release"):
        nus_prep.load_nuscenes(raw, "v1.0-trainval")


def test_thresholds_filter_and_are_counted(synth_nuscenes_root, tmp_path):
    with pytest.raises(Exception, match="no pair was kept"):
        nus_prep.prepare(synth_nuscenes_root, tmp_path / "o", preset=PRESET, workers=0,
                         overrides=["num_points=2048", "min_points=10000000"])
    manifest = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert sum(manifest["filtered"].values()) == manifest["inputs"]["kept_sweeps"]
