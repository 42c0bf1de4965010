"""Synthetic KITTI odometry (corri2p.synth): real layout, read by pykitti, geometrically true."""

from __future__ import annotations

import hashlib
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pykitti
import pytest

from corri2p.geometry import in_image_mask, project, transform_points
from corri2p.synth import generate_kitti, kitti_parts, render_object_ids
from corri2p.synth.kitti_writer import camera_offset
from corri2p.synth.scene import CLS
from corri2p.synth.truth import kitti_visible

REPO = Path(__file__).resolve().parent.parent
FLOAT = r"-?\d\.\d{12}e[+-]\d\d"


def _files(root: Path, seq: str) -> dict[str, str]:
    paths = sorted((root / "sequences" / seq).rglob("*")) + [root / "poses" / f"{seq}.txt"]
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in paths if p.is_file()}


def test_layout_and_calib_text(synth_kitti_root):
    for seq in ("00", "09"):
        d = synth_kitti_root / "sequences" / seq
        assert sorted(p.name for p in (d / "velodyne").iterdir()) == [
            "000000.bin", "000001.bin", "000002.bin"]
        assert len(list((d / "image_2").glob("*.png"))) == 3
        assert len(list((d / "image_3").glob("*.png"))) == 3
        lines = (d / "calib.txt").read_text().splitlines()
        assert [ln.split(":")[0] for ln in lines] == ["P0", "P1", "P2", "P3", "Tr"]
        for ln in lines:
            assert re.fullmatch(r"(P[0-3]|Tr): " + " ".join([FLOAT] * 12), ln), ln
        assert len((d / "times.txt").read_text().splitlines()) == 3
        poses = (synth_kitti_root / "poses" / f"{seq}.txt").read_text().splitlines()
        assert len(poses) == 3 and all(len(p.split()) == 12 for p in poses)


def test_pykitti_reads_it(synth_kitti_root):
    for seq, wh in (("00", (1241, 376)), ("09", (1226, 370))):
        d = pykitti.odometry(str(synth_kitti_root), seq)
        assert len(d) == 3
        assert d.get_cam2(0).size == wh and d.get_cam3(2).size == wh
        velo = d.get_velo(1)
        assert velo.dtype == np.float32 and velo.shape[1] == 4 and len(velo) > 60_000
        assert 0 <= velo[:, 3].min() and velo[:, 3].max() <= 1
        np.testing.assert_allclose(d.poses[0], np.eye(4), atol=1e-6)
        step = np.linalg.norm(d.poses[1][:3, 3] - d.poses[0][:3, 3])
        assert 0.4 < step < 1.3  # about a metre a frame
        assert np.all(np.diff([t.total_seconds() for t in d.timestamps]) > 0.09)
        # the protocol's T_2 @ Tr and pykitti's (which ignores ty, tz) agree within 1 cm
        T2 = camera_offset(d.calib.P_rect_20) @ d.calib.T_cam0_velo
        np.testing.assert_allclose(T2, d.calib.T_cam2_velo, atol=1e-2)
        R = d.calib.T_cam0_velo[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
        # velodyne about 1.73 m above the road: most low points near z = -1.73
        near = velo[np.linalg.norm(velo[:, :2], axis=1) < 12]
        assert abs(np.percentile(near[:, 2], 5) + 1.73) < 0.1


def _agreement(ids_img, uv, ids_pts, margin=2):
    """Fraction of points whose pixel shows their object, over points away from id edges."""
    H, W = ids_img.shape
    px = np.round(uv).astype(int)
    ok = (px[:, 0] >= margin) & (px[:, 0] < W - margin) & (px[:, 1] >= margin) & (
        px[:, 1] < H - margin)
    px, ids_pts = px[ok], ids_pts[ok]
    uniform = np.ones(len(px), bool)
    for dy in range(-margin, margin + 1):
        for dx in range(-margin, margin + 1):
            uniform &= ids_img[px[:, 1] + dy, px[:, 0] + dx] == ids_img[px[:, 1], px[:, 0]]
    hit = ids_img[px[:, 1], px[:, 0]] == ids_pts
    return hit[uniform], ids_pts[uniform]


@pytest.mark.parametrize("cam", [2, 3])
def test_points_land_on_their_object_pixels(synth_kitti_root, synth_kitti_ids, cam):
    """Project LiDAR points with the calibration as pykitti reads it (protocol T_i @ Tr, K_i)
    into the object-id render: points of each object land on that object's pixels."""
    for seq in ("00", "09"):
        d = pykitti.odometry(str(synth_kitti_root), seq)
        P = getattr(d.calib, f"P_rect_{cam}0")
        T_cam_velo = camera_offset(P) @ d.calib.T_cam0_velo
        for k in range(3):
            velo = d.get_velo(k)
            ids_pts = np.load(synth_kitti_ids / "sequences" / seq / "velodyne" / f"{k:06d}.npy")
            ids_img = cv2.imread(str(synth_kitti_ids / "sequences" / seq / f"image_{cam}" /
                                     f"{k:06d}.png"), cv2.IMREAD_UNCHANGED)
            assert len(ids_pts) == len(velo) and ids_img.shape == (d.get_cam2(k).size[1],
                                                                   d.get_cam2(k).size[0])
            X = transform_points(T_cam_velo, velo[:, :3].astype(float))
            uv, z = project(P[:, :3], X)
            inside = in_image_mask(uv, z, ids_img.shape[1], ids_img.shape[0])
            hit_all, _ = _agreement(ids_img, uv[inside], ids_pts[inside].astype(int))
            assert hit_all.mean() > 0.9, (seq, k, hit_all.mean())  # occlusions included
            # the camera sits 0.27 m ahead of and 8 cm below the velodyne: leave out points
            # it cannot see (parallax occlusion), then agreement must be near perfect
            inside &= kitti_visible(synth_kitti_root, seq, k, cam, X)
            hit, obj = _agreement(ids_img, uv[inside], ids_pts[inside].astype(int))
            assert len(hit) > 5000 and hit.mean() > 0.98, (seq, k, hit.mean())
            u, c = np.unique(obj, return_counts=True)
            for o in u[np.argsort(-c)][:5]:  # the five objects with most points, one by one
                assert hit[obj == o].mean() > 0.97, (seq, k, o, hit[obj == o].mean())


def test_render_object_ids_matches_the_written_render(synth_kitti_root, synth_kitti_ids):
    d = pykitti.odometry(str(synth_kitti_root), "09")
    K = d.calib.K_cam3
    velo = d.get_velo(2)[:, :3].astype(float)
    X = transform_points(camera_offset(d.calib.P_rect_30) @ d.calib.T_cam0_velo, velo)
    ids_img, ids_pts = render_object_ids(synth_kitti_root, "09", "000002", "image_3", K,
                                         (370, 1226), X)
    written = cv2.imread(str(synth_kitti_ids / "sequences/09/image_3/000002.png"),
                         cv2.IMREAD_UNCHANGED)
    assert (ids_img == written).mean() > 0.999
    # closest-surface ids of the noisy points agree with the ray-cast ids of the scan
    scan_ids = np.load(synth_kitti_ids / "sequences/09/velodyne/000002.npy")
    assert (ids_pts == scan_ids).mean() > 0.97


def test_scene_content_and_texture(synth_kitti_root, synth_kitti_ids):
    from corri2p.synth.truth import _kitti_setup

    scene = _kitti_setup(str(synth_kitti_root), "00").scene
    ids = np.load(synth_kitti_ids / "sequences/00/velodyne/000000.npy")
    classes = set(scene.obj_class[ids].tolist())
    for name in ("road", "sidewalk", "building", "car"):
        assert CLS[name] in classes, name
    assert len(np.unique(ids)) > 30
    img = cv2.imread(str(synth_kitti_root / "sequences/00/image_2/000000.png"))
    assert len(cv2.SIFT_create().detect(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))) > 500
    velo = np.fromfile(synth_kitti_root / "sequences/00/velodyne/000000.bin", np.float32)
    inten = velo.reshape(-1, 4)[:, 3]
    assert inten.std() > 0.05  # reflectivity differs by class and texture


def test_same_seed_same_bytes_and_other_seed_differs(synth_kitti_root, synth_kitti_ids,
                                                     tmp_path):
    # written in parts by 2 processes (one frame each), byte-identical to the fixture's
    # sequence written whole in one process, object ids included
    again = generate_kitti(tmp_path / "a", sequences=["00"], frames=3, seed=0, size="tiny",
                           workers=2, ids_out=tmp_path / "ids", part_frames=1)
    assert _files(again, "00") == _files(synth_kitti_root, "00")
    assert len((again / "poses" / "00.txt").read_text().splitlines()) == 3
    ids = {p.relative_to(tmp_path / "ids"): p.read_bytes()
           for p in sorted((tmp_path / "ids").rglob("*")) if p.is_file()}
    assert ids and ids == {p: (synth_kitti_ids / p).read_bytes() for p in ids}
    other = generate_kitti(tmp_path / "b", sequences=["00"], frames=1, seed=1, size="tiny")
    a = (other / "sequences/00/velodyne/000000.bin").read_bytes()
    assert a != (synth_kitti_root / "sequences/00/velodyne/000000.bin").read_bytes()


def test_parallel_parts_cover_every_frame_once_largest_first():
    counts = {"00": 100, "01": 50, "09": 40, "10": 40}
    parts = kitti_parts(counts, workers=2)
    sizes = [len(fr) for _, fr in parts]
    assert sizes == sorted(sizes, reverse=True) and max(sizes) <= 29  # ceil(230 / 8)
    for seq, n in counts.items():
        covered = sorted(k for s, fr in parts if s == seq for k in fr)
        assert covered == list(range(n)), seq
    assert kitti_parts({"00": 3}, workers=1, part_frames=1) == [
        ("00", range(0, 1)), ("00", range(1, 2)), ("00", range(2, 3))]
    # many workers: parts near min_frames (8) frames, not a scene rebuild every 4 frames
    assert {len(fr) for _, fr in kitti_parts(counts, workers=16)} == {7, 8}
    assert kitti_parts({"00": 5}, workers=2) == [("00", range(0, 5))]


def test_refuses_to_overwrite_and_empty_sequences(synth_kitti_root, tmp_path):
    from corri2p.errors import Corri2pError

    with pytest.raises(Corri2pError, match="exists"):
        generate_kitti(synth_kitti_root, sequences=["00"], frames=1)
    for workers in (1, 2):
        with pytest.raises(Corri2pError, match="sequence 00: 0 frames"):
            generate_kitti(tmp_path / f"w{workers}", sequences=["00"], frames=0,
                           workers=workers)


def test_cli_writes_a_sequence(tmp_path):
    out = tmp_path / "k"
    proc = subprocess.run([sys.executable, str(REPO / "prep" / "synth.py"), "--format", "kitti",
                           "--out", str(out), "--sequences", "04", "--frames", "1",
                           "--size", "tiny", "--az-step", "0.4"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    d = pykitti.odometry(str(out), "04")
    assert len(d) == 1 and d.get_cam2(0).size == (1226, 370)
    assert 20_000 < len(d.get_velo(0)) < 60_000  # 900 azimuth columns instead of 1800
    proc = subprocess.run([sys.executable, str(REPO / "prep" / "synth.py"), "--format", "kitti",
                           "--out", str(out), "--sequences", "04", "--frames", "1"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "exists" in proc.stderr
