"""Synthetic nuScenes (corri2p.synth): loads in nuscenes-devkit 1.2.0, geometrically true."""

from __future__ import annotations

import hashlib
import json

import cv2
import numpy as np
import pytest
from nuscenes.nuscenes import NuScenes
from nuscenes.utils import splits
from nuscenes.utils.data_classes import LidarPointCloud
from nuscenes.utils.geometry_utils import points_in_box
from pyquaternion import Quaternion

from corri2p.geometry import in_image_mask, project, se3_inverse, transform_points
from corri2p.synth import generate_nuscenes, render_object_ids_nuscenes
from corri2p.synth.nuscenes_writer import scene_for
from corri2p.synth.truth import visible

TABLES = ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor", "log",
          "map", "category", "attribute", "visibility", "instance", "sample_annotation")


@pytest.fixture(scope="module")
def nusc(synth_nuscenes_root):
    return NuScenes(version="v1.0-mini", dataroot=str(synth_nuscenes_root), verbose=False)


def _T(rec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Quaternion(rec["rotation"]).rotation_matrix
    T[:3, 3] = rec["translation"]
    return T


def _global_pose(nusc, sd_token) -> np.ndarray:
    sd = nusc.get("sample_data", sd_token)
    return _T(nusc.get("ego_pose", sd["ego_pose_token"])) @ _T(
        nusc.get("calibrated_sensor", sd["calibrated_sensor_token"]))


def _chain(nusc, sd_token):
    out = [nusc.get("sample_data", sd_token)]
    while out[-1]["next"]:
        out.append(nusc.get("sample_data", out[-1]["next"]))
    return out


def test_tables_and_official_mini_split(synth_nuscenes_root, nusc):
    for t in TABLES:
        assert (synth_nuscenes_root / "v1.0-mini" / f"{t}.json").exists()
    day = {s["name"] for s in nusc.scene if "night" not in s["description"].lower()}
    night = {s["name"] for s in nusc.scene if "night" in s["description"].lower()}
    assert day & set(splits.mini_train) and day & set(splits.mini_val)
    assert night == {"scene-1077"}
    assert {s["name"] for s in nusc.scene} <= set(splits.mini_train) | set(splits.mini_val)


def test_sweep_chains_key_frames_and_files(nusc):
    for scene in nusc.scene:
        sample = nusc.get("sample", scene["first_sample_token"])
        assert scene["nbr_samples"] == 4
        lidar = _chain(nusc, sample["data"]["LIDAR_TOP"])
        assert len(lidar) == 40 and lidar[0]["prev"] == ""
        us = np.array([s["timestamp"] for s in lidar])
        assert np.all(np.abs(np.diff(us) - 50_000) < 5_000)  # 20 Hz
        keys = [s["is_key_frame"] for s in lidar]
        assert keys == [i % 10 == 0 for i in range(40)]
        for s in lidar:
            folder = "samples" if s["is_key_frame"] else "sweeps"
            assert s["filename"].startswith(f"{folder}/LIDAR_TOP/") and s["filename"].endswith(
                ".pcd.bin")
        raw = np.fromfile(nusc.get_sample_data_path(lidar[5]["token"]), np.float32)
        assert raw.size % 5 == 0
        pts = raw.reshape(-1, 5)
        assert len(pts) > 20_000
        assert set(np.unique(pts[:, 4])) <= set(range(32)) and len(np.unique(pts[:, 4])) > 25
        assert pts[:, 3].min() >= 0 and pts[:, 3].max() <= 255 and np.all(pts[:, 3] % 1 == 0)
        ego = (np.abs(pts[:, 0]) < 0.8) & (np.abs(pts[:, 1]) < 2.7)
        assert 0 < ego.sum() < 0.05 * len(pts)  # a few points on the own roof
        cams = _chain(nusc, sample["data"]["CAM_FRONT"])
        assert sum(c["is_key_frame"] for c in cams) == 4
        for c in cams:
            img = cv2.imread(nusc.get_sample_data_path(c["token"]))
            assert img.shape == (900, 1600, 3) and c["width"] == 1600 and c["height"] == 900


def test_devkit_accessors(nusc):
    sample = nusc.sample[0]
    path, boxes, K = nusc.get_sample_data(sample["data"]["LIDAR_TOP"])
    pc = LidarPointCloud.from_file(path)
    assert pc.points.shape[0] == 4 and pc.points.shape[1] > 20_000
    assert K is None and len(boxes) > 0
    path, boxes, K = nusc.get_sample_data(sample["data"]["CAM_FRONT"])
    assert path.endswith(".jpg") and K.shape == (3, 3)
    # annotated parked cars hold LiDAR points of the key frame
    anns = [nusc.get("sample_annotation", a) for a in sample["anns"]]
    ann = max(anns, key=lambda a: a["num_lidar_pts"])
    assert ann["num_lidar_pts"] > 50
    assert ann["category_name"] == "vehicle.car" and ann["num_lidar_pts"] > 0
    _, boxes, _ = nusc.get_sample_data(sample["data"]["LIDAR_TOP"], selected_anntokens=[
        ann["token"]])
    pc = LidarPointCloud.from_file(nusc.get_sample_data_path(sample["data"]["LIDAR_TOP"]))
    assert points_in_box(boxes[0], pc.points[:3], wlh_factor=1.05).sum() > 0.95 * ann[
        "num_lidar_pts"]


def test_night_images_are_dark(nusc):
    mean = {}
    for scene in nusc.scene:
        sample = nusc.get("sample", scene["first_sample_token"])
        img = cv2.imread(nusc.get_sample_data_path(sample["data"]["CAM_FRONT"]))
        mean[scene["name"]] = img.mean()
    assert mean["scene-1077"] < 40 < min(mean["scene-0061"], mean["scene-0103"])


def test_points_land_on_their_object_pixels(synth_nuscenes_root, synth_nuscenes_ids, nusc):
    """Key-frame LiDAR into the key-frame CAM_FRONT through both ego poses and calibrations as
    the tables state them: points land on pixels of their own object."""
    for scene in nusc.scene:
        sc, _ = scene_for(scene["name"], 40, 0)
        sample = nusc.get("sample", nusc.get("sample", scene["first_sample_token"])["next"])
        lt, ct = sample["data"]["LIDAR_TOP"], sample["data"]["CAM_FRONT"]
        pc = LidarPointCloud.from_file(nusc.get_sample_data_path(lt)).points[:3].T
        ids_pts = np.load(str(synth_nuscenes_ids / nusc.get("sample_data", lt)["filename"]) +
                          ".npy").astype(int)
        ids_img = cv2.imread(str(synth_nuscenes_ids / nusc.get("sample_data", ct)["filename"]) +
                             ".png", cv2.IMREAD_UNCHANGED)
        T_g_cam = _global_pose(nusc, ct)
        X = transform_points(se3_inverse(T_g_cam) @ _global_pose(nusc, lt), pc.astype(float))
        K = np.array(nusc.get("calibrated_sensor", nusc.get("sample_data", ct)[
            "calibrated_sensor_token"])["camera_intrinsic"])
        uv, z = project(K, X)
        T_map_cam = T_g_cam.copy()
        T_map_cam[:3, 3] -= scene_for(scene["name"], 40, 0)[1]
        inside = in_image_mask(uv, z, 1600, 900) & visible(sc, T_map_cam, X)
        px = np.round(uv[inside]).astype(int)
        m = 3  # the camera was rendered at half resolution and upsampled: skip id edges
        ok = (px[:, 0] >= m) & (px[:, 0] < 1600 - m) & (px[:, 1] >= m) & (px[:, 1] < 900 - m)
        px, obj = px[ok], ids_pts[inside][ok]
        centre = ids_img[px[:, 1], px[:, 0]]
        uniform = np.ones(len(px), bool)
        for dy in range(-m, m + 1):
            for dx in range(-m, m + 1):
                uniform &= ids_img[px[:, 1] + dy, px[:, 0] + dx] == centre
        hit = (centre == obj)[uniform]
        assert len(hit) > 2000 and hit.mean() > 0.97, (scene["name"], hit.mean())
        ids_r, ids_p = render_object_ids_nuscenes(synth_nuscenes_root, scene["name"], T_g_cam,
                                                  K, (900, 1600), X)
        assert (ids_r == ids_img).mean() > 0.97
        assert (ids_p == ids_pts).mean() > 0.97


def _digest(root):
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.suffix != ".json" and p.name != "synth.json":
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def test_same_seed_same_bytes(synth_nuscenes_root, tmp_path):
    """One scene generated alone equals that scene in the fixture, files and table rows."""
    one = generate_nuscenes(tmp_path / "n", scenes=1, size="tiny", seed=0)
    mine = _digest(one)
    ref = _digest(synth_nuscenes_root)
    assert mine and all(ref[k] == v for k, v in mine.items())
    for t in TABLES:
        a = json.loads((one / "v1.0-mini" / f"{t}.json").read_text())
        b = json.loads((synth_nuscenes_root / "v1.0-mini" / f"{t}.json").read_text())
        assert a == b[: len(a)], t


def test_other_versions_use_official_names(tmp_path):
    root = generate_nuscenes(tmp_path / "tv", version="v1.0-trainval", scenes=2, size="tiny",
                             sweeps=12, cam_hz=2.0)
    nusc = NuScenes(version="v1.0-trainval", dataroot=str(root), verbose=False)
    names = [s["name"] for s in nusc.scene]
    assert names[0] in splits.train and names[1] in splits.val
