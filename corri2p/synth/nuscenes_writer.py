"""Write synthetic nuScenes scenes in the layout of a release (``v1.0-mini`` by default).

``<version>/*.json`` (the 13 tables the devkit loads), ``samples/{LIDAR_TOP,CAM_FRONT}/`` for
key frames (2 Hz), ``sweeps/{LIDAR_TOP,CAM_FRONT}/`` for the rest (LiDAR at 20 Hz, the camera
at ``cam_hz``), ``maps/<token>.png`` (drivable-surface mask, 0.1 m a pixel).
LiDAR files are ``.pcd.bin``: float32 (N, 5) x, y, z, intensity (0..255), ring, in the sensor
frame (x right, y forward, z up). Every sensor pose used for rendering is rebuilt from the
values written to the tables (the quaternion formula of :mod:`corri2p.exact`).
"""

from __future__ import annotations

import datetime as dt
import hashlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .. import exact
from ..geometry import rng_for, scale_intrinsics, se3_inverse
from . import textures as tx
from .camera import random_lighting, render
from .lidar import LidarModel, scan
from .route import make_trajectory
from .scene import CLS, OPEN, Caster, MeshBuilder, build_scene

CAM_K = [[1266.417203046554, 0.0, 816.2670197447984], [0.0, 1266.417203046554, 491.50706579294757],
         [0.0, 0.0, 1.0]]
CAM_WH = (1600, 900)
LOCATIONS = ("singapore-onenorth", "boston-seaport", "singapore-queenstown",
             "singapore-hollandvillage")


@dataclass
class SceneSpec:
    """What to generate for one scene."""

    name: str
    night: bool
    n_sweeps: int
    cam_hz: float
    index: int


def token(*parts) -> str:
    """A 32-hex-digit token derived from its parts (deterministic)."""
    return hashlib.blake2b("|".join(map(str, parts)).encode(), digest_size=16).hexdigest()


def _quat(R: np.ndarray) -> list[float]:
    return exact.matrix_to_quaternion(R).tolist()


def _T(translation, rotation) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = exact.quaternion_to_matrix(rotation)
    T[:3, 3] = translation
    return T


def _ego_caster(T_lidar_ego: np.ndarray) -> Caster:
    """The roof under the sensor (ego frame: 1.2 x 1.0 m, 0.4 m below the LiDAR), expressed
    in the LiDAR frame: only the lowest beams see it, as on the real vehicle."""
    b = MeshBuilder()
    c = se3_inverse(T_lidar_ego)[:3, 3]
    b.box([c[0], c[1], c[2] - 0.45], [1.2, 1.0, 0.1], 0.0, 1, tx.EGO)
    v = exact.matmul(np.concatenate(b.verts), T_lidar_ego[:3, :3].T) + T_lidar_ego[:3, 3]
    return Caster(v, np.concatenate(b.tris))


def _scene_rng(name: str, n_sweeps: int, seed: int):
    srng = rng_for(seed, f"nuscenes/{name}", "scene")
    scene = build_scene(int(srng.integers(1 << 62)), n_streets=3 if n_sweeps < 200 else 4,
                        layout=OPEN)
    return scene, srng


def _offset(scene) -> np.ndarray:
    """Map frame to global frame: a translation keeping global coordinates positive."""
    return np.array([150.0 - scene.city.xs[0], 150.0 - scene.city.ys[0], 0.0])


def scene_for(name: str, n_sweeps: int, seed: int):
    """The scene of ``name`` and its map-to-global offset (``X_global = X_map + offset``)."""
    scene, _ = _scene_rng(name, n_sweeps, seed)
    return scene, _offset(scene)


def write_scene(root: Path, version: str, spec: SceneSpec, seed: int, lidar: LidarModel,
                tables: dict[str, list], cam_scale: float = 1.0, ids_root: Path | None = None,
                progress=None) -> None:
    """Generate scene ``spec``, write its files under ``root`` and append its table records."""
    scene, srng = _scene_rng(spec.name, spec.n_sweeps, seed)
    traj = make_trajectory(srng, scene.city, spec.n_sweeps * 0.05 + 1.0,
                           v_max=float(srng.uniform(9.0, 12.0)))
    light = random_lighting(srng, night=spec.night)
    loc = LOCATIONS[spec.index % len(LOCATIONS)]
    hour = int(srng.integers(19, 23)) if spec.night else int(srng.integers(8, 17))
    tz = 8 if loc.startswith("singapore") else -4
    start = dt.datetime(2018, 7, 23, hour, int(srng.integers(60)), int(srng.integers(60)),
                        tzinfo=dt.timezone(dt.timedelta(hours=tz))) + dt.timedelta(
        days=int(spec.index))
    t0_us = int(start.timestamp() * 1e6) + int(srng.integers(1_000_000))
    vehicle = "n015" if tz == 8 else "n008"
    logfile = f"{vehicle}-{start.strftime('%Y-%m-%d-%H-%M-%S')}{start.strftime('%z')}"
    offset = _offset(scene)

    log_tok, scene_tok, map_tok = token(seed, spec.name, "log"), token(seed, spec.name), token(
        seed, spec.name, "map")
    tables["log"].append(dict(token=log_tok, logfile=logfile, vehicle=vehicle,
                              date_captured=start.strftime("%Y-%m-%d"), location=loc))
    map_name = f"maps/{map_tok}.png"
    _write_map(root / map_name, scene.city, offset)
    tables["map"].append(dict(category="semantic_prior", token=map_tok, filename=map_name,
                              log_tokens=[log_tok]))

    # calibration, slightly different per log as in the real data
    crng = rng_for(seed, f"nuscenes/{spec.name}", "calib")
    small = lambda s: exact.rotation_from_rotvec(crng.normal(0, s, 3))  # noqa: E731
    R_ego_lidar = exact.matmul(exact.rotation_z(-np.pi / 2), small(0.004))
    R_ego_cam = exact.matmul(np.array([[0, 0, 1.0], [-1, 0, 0], [0, -1, 0]]), small(0.004))
    cs = {}
    for ch, trans, R, K in (("LIDAR_TOP", [0.943713, 0.0, 1.84023], R_ego_lidar, []),
                            ("CAM_FRONT", [1.70079, 0.0159456, 1.51096], R_ego_cam, CAM_K)):
        trans = (np.array(trans) + crng.normal(0, 0.005, 3)).tolist()
        rec = dict(token=token(seed, spec.name, "cs", ch), sensor_token=token("sensor", ch),
                   translation=trans, rotation=_quat(R), camera_intrinsic=K)
        tables["calibrated_sensor"].append(rec)
        cs[ch] = rec
    T_ego_lidar = _T(cs["LIDAR_TOP"]["translation"], cs["LIDAR_TOP"]["rotation"])
    T_ego_cam = _T(cs["CAM_FRONT"]["translation"], cs["CAM_FRONT"]["rotation"])
    ego = (_ego_caster(se3_inverse(T_ego_lidar)), scene.ego_obj)

    # time line: LiDAR sweeps at 20 Hz, key frames every 10th, camera frames at cam_hz
    lidar_us = t0_us + np.round(np.arange(spec.n_sweeps) * 50_000 + srng.normal(
        0, 300, spec.n_sweeps)).astype(np.int64)
    key_idx = np.arange(0, spec.n_sweeps, 10)
    per_key = max(int(round(spec.cam_hz / 2)), 1)
    cam_us = np.concatenate([lidar_us[k] - 12_500 + np.round(np.arange(per_key) * 1e6 /
                                                                   (2 * per_key)).astype(np.int64)
                             for k in key_idx])
    cam_us = cam_us[cam_us - t0_us + 12_500 < spec.n_sweeps * 50_000]
    cam_key = np.zeros(len(cam_us), bool)
    cam_key[::per_key] = True

    sample_toks = [token(seed, spec.name, "sample", i) for i in range(len(key_idx))]
    for i, k in enumerate(key_idx):
        tables["sample"].append(dict(
            token=sample_toks[i], timestamp=int(lidar_us[k]), scene_token=scene_tok,
            prev=sample_toks[i - 1] if i > 0 else "",
            next=sample_toks[i + 1] if i + 1 < len(key_idx) else ""))
    sample_us = lidar_us[key_idx]
    desc = _describe(traj, spec.n_sweeps * 0.05, spec.night)
    tables["scene"].append(dict(token=scene_tok, log_token=log_tok, nbr_samples=len(key_idx),
                                first_sample_token=sample_toks[0],
                                last_sample_token=sample_toks[-1], name=spec.name,
                                description=desc))

    lidar_key = np.zeros(spec.n_sweeps, bool)
    lidar_key[key_idx] = True
    car_pts: dict[int, list[int]] = {}
    for ch, stamps, keys in (("LIDAR_TOP", lidar_us, lidar_key), ("CAM_FRONT", cam_us, cam_key)):
        toks = [token(seed, spec.name, ch, i) for i in range(len(stamps))]
        for i, (us, key) in enumerate(zip(stamps, keys)):
            q = traj.pose((us - t0_us) * 1e-6)
            ego_rec = dict(token=token(seed, spec.name, "ego", ch, i), timestamp=int(us),
                           rotation=_quat(q[:3, :3]), translation=(q[:3, 3] + offset).tolist())
            tables["ego_pose"].append(ego_rec)
            T_map_ego = _T(ego_rec["translation"], ego_rec["rotation"])
            T_map_ego[:3, 3] -= offset
            folder = "samples" if key else "sweeps"
            ext = "pcd.bin" if ch == "LIDAR_TOP" else "jpg"
            fname = f"{folder}/{ch}/{logfile}__{ch}__{int(us)}.{ext}"
            si = min(int(np.searchsorted(sample_us, us)), len(sample_us) - 1)
            wh = CAM_WH if ch == "CAM_FRONT" else (0, 0)
            tables["sample_data"].append(dict(
                token=toks[i], sample_token=sample_toks[si], ego_pose_token=ego_rec["token"],
                calibrated_sensor_token=cs[ch]["token"], timestamp=int(us),
                fileformat="pcd" if ch == "LIDAR_TOP" else "jpg", is_key_frame=bool(key),
                height=wh[1], width=wh[0], filename=fname,
                prev=toks[i - 1] if i > 0 else "", next=toks[i + 1] if i + 1 < len(stamps) else ""))
            path = root / fname
            path.parent.mkdir(parents=True, exist_ok=True)
            frng = rng_for(seed, f"nuscenes/{spec.name}/{ch}/{i}", "sensor")
            if ch == "LIDAR_TOP":
                pts = scan(scene, exact.compose(T_map_ego, T_ego_lidar), lidar, frng, ego=ego)
                cloud = np.c_[pts["points"], np.round(pts["intensity"] * 255), pts["ring"]]
                cloud.astype(np.float32).tofile(path)
                ids = pts["obj"]
                if key:
                    cars = ids[scene.obj_class[ids] == CLS["car"]]
                    u, c = np.unique(cars, return_counts=True)
                    for o, n in zip(u.tolist(), c.tolist()):
                        car_pts.setdefault(o, []).append((int(np.flatnonzero(key_idx == i)[0]), n))
            else:
                K = scale_intrinsics(np.array(CAM_K), cam_scale)
                w, h = int(round(CAM_WH[0] * cam_scale)), int(round(CAM_WH[1] * cam_scale))
                rgb, ids = render(scene, K, w, h, exact.compose(T_map_ego, T_ego_cam), light,
                                  frng)
                if cam_scale != 1.0:
                    rgb = cv2.resize(rgb, CAM_WH, interpolation=cv2.INTER_LINEAR)
                    ids = cv2.resize(ids, CAM_WH, interpolation=cv2.INTER_NEAREST)
                ok, jpg = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])
                path.write_bytes(jpg.tobytes())
            if ids_root is not None:
                ip = ids_root / fname
                ip.parent.mkdir(parents=True, exist_ok=True)
                if ch == "LIDAR_TOP":
                    np.save(str(ip) + ".npy", ids.astype(np.uint16))
                else:
                    cv2.imwrite(str(ip) + ".png", ids.astype(np.uint16))
            if progress is not None:
                progress.update(1)
    _annotate(tables, scene, car_pts, sample_toks, offset, seed, spec.name)


def _annotate(tables, scene, car_pts, sample_toks, offset, seed, scene_name):
    """One instance per parked car seen by a key-frame sweep; one box per key frame seen."""
    cat, attr = token("category", "vehicle.car"), token("attribute", "vehicle.parked")
    for o in sorted(car_pts):
        x, y, _, yaw, l, w, h = scene.obj_params[o][:7].astype(float)
        seen = car_pts[o]
        inst = token(seed, scene_name, "instance", o)
        toks = [token(seed, scene_name, "ann", o, k) for k, _ in seen]
        for j, (k, n) in enumerate(seen):
            tables["sample_annotation"].append(dict(
                token=toks[j], sample_token=sample_toks[k], instance_token=inst,
                visibility_token="4", attribute_tokens=[attr],
                translation=[x + offset[0], y + offset[1], h / 2], size=[w, l, h],
                rotation=[float(exact.cos(yaw / 2)), 0.0, 0.0, float(exact.sin(yaw / 2))],
                prev=toks[j - 1] if j > 0 else "", next=toks[j + 1] if j + 1 < len(toks) else "",
                num_lidar_pts=int(n), num_radar_pts=0))
        tables["instance"].append(dict(token=inst, category_token=cat, nbr_annotations=len(toks),
                                       first_annotation_token=toks[0],
                                       last_annotation_token=toks[-1]))


def _describe(traj, duration: float, night: bool) -> str:
    s_end = np.interp(duration, traj.t, traj.s)
    turn = np.degrees(np.interp(s_end, traj.s, traj.yaw) - traj.yaw[0])
    words = ["parked cars", "trees", "street lights"]
    words.append("turn left" if turn > 45 else "turn right" if turn < -45 else "straight road")
    if night:
        return "Night, " + ", ".join(words) + ", night driving"
    return ", ".join(["Day"] + words)


def _write_map(path: Path, city, offset: np.ndarray, res: float = 0.1) -> None:
    """Drivable-surface mask: 255 on the streets, image row 0 at the top (max global y)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    w = int((city.xs[-1] + offset[0] + 150.0) / res)
    h = int((city.ys[-1] + offset[1] + 150.0) / res)
    gx = (np.arange(w) + 0.5) * res - offset[0]
    gy = (h - np.arange(h) - 0.5) * res - offset[1]
    colmask = np.any(np.abs(gx[None, :] - city.xs[:, None]) < city.hw_x[:, None], axis=0)
    rowmask = np.any(np.abs(gy[None, :] - city.ys[:, None]) < city.hw_y[:, None], axis=0)
    colmask &= (gx > city.xs[0] - 60) & (gx < city.xs[-1] + 60)
    rowmask &= (gy > city.ys[0] - 60) & (gy < city.ys[-1] + 60)
    mask = (colmask[None, :] & ((gy > city.ys[0] - 60) & (gy < city.ys[-1] + 60))[:, None])
    mask |= rowmask[:, None] & ((gx > city.xs[0] - 60) & (gx < city.xs[-1] + 60))[None, :]
    cv2.imwrite(str(path), (mask * 255).astype(np.uint8))
