"""nuScenes prep through nuscenes-devkit: accumulated LiDAR sweeps + CAM_FRONT to HDF5 pairs.

Pair list (in the parent process, with ``nuscenes.nuscenes.NuScenes``): daytime scenes only
(description without "night"), every ``sweep_step``-th LIDAR_TOP sample_data of each scene's
chain, and for each a CAM_FRONT image whose ego pose lies within ``cam_max_dist`` of the sweep's
(walking the camera chain from the sweep's sample both ways while under the distance), chosen
by a seeded draw. Every transform a worker needs is resolved here, so workers only read files.

Points (in the workers): each of the sweep and its chain neighbours at offsets +-4, +-8, +-12
(those that exist: at the chain ends fewer are accumulated) is read with
``LidarPointCloud.from_file``, its ego-vehicle points (|x| < 0.8 and |y| < 2.7 in the LiDAR
frame) dropped, and it is moved into the camera frame through its ego pose and calibration:
``T_cam_lidar = inv(T_ego_cam) inv(T_global_ego(t_cam)) T_global_ego(t_sweep) T_ego_lidar``.
The union is voxel-downsampled (0.3 m); a sample with fewer than ``min_points`` points, or
with ``min_in_image`` or fewer points projecting into the image with z > 0, is filtered out.
The image loses its top ``top_crop`` rows and is resized; no normals (zeros).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import exact
from ..conf import conf_to_dict
from ..errors import InputError
from ..geometry import in_image_mask, project, rng_for, se3_from_Rt, se3_inverse, transform_points
from .cloud import nearest_intensity, perturb_pair, sample_fixed, voxel_downsample
from .engine import Filtered, PrepResult, Task, run_preset_prep
from .image import prepare_image, read_image
from .presets import load_preset

__all__ = ["VERSIONS", "load_nuscenes", "list_tasks", "read_sweep", "process_sample", "prepare"]

VERSIONS = ("v1.0-mini", "v1.0-trainval", "v1.0-test")
TABLES = ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor",
          "ego_pose", "log", "scene", "sample", "sample_data", "sample_annotation", "map")


def load_nuscenes(root: str | Path, version: str):
    """``NuScenes(version, root)`` with each table checked first, so that a missing or broken
    table is reported as ``<file>: <problem>`` instead of a devkit assertion."""
    from nuscenes.nuscenes import NuScenes

    root = Path(root)
    if version not in VERSIONS:
        raise InputError(root, f"unknown nuScenes version {version!r} "
                               f"(one of {', '.join(VERSIONS)})")
    table_dir = root / version
    if not table_dir.is_dir():
        raise InputError(table_dir, "no such nuScenes release folder (tables)")
    for table in TABLES:
        path = table_dir / f"{table}.json"
        if not path.is_file():
            raise InputError(path, "missing nuScenes table")
        try:
            rows = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise InputError(path, f"not valid JSON ({e.__class__.__name__}: {e})") from None
        if not isinstance(rows, list):
            raise InputError(path, "a nuScenes table must be a JSON list of records")
    try:
        return NuScenes(version=version, dataroot=str(root), verbose=False)
    except (KeyError, AssertionError, TypeError, ValueError) as e:
        raise InputError(table_dir, f"inconsistent nuScenes tables ({e.__class__.__name__}: {e})"
                         ) from None


def _pose(record: Mapping[str, Any]) -> np.ndarray:
    """4x4 transform of a nuScenes ego_pose / calibrated_sensor record (quaternion w, x, y, z)."""
    return se3_from_Rt(exact.quaternion_to_matrix(record["rotation"]), record["translation"])


def _chain(nusc, first_sd_token: str) -> list[dict[str, Any]]:
    chain, token = [], first_sd_token
    while token:
        sd = nusc.get("sample_data", token)
        chain.append(sd)
        token = sd["next"]
    return chain


def _T_global_sensor(nusc, sd: Mapping[str, Any]) -> np.ndarray:
    ego = _pose(nusc.get("ego_pose", sd["ego_pose_token"]))
    calib = _pose(nusc.get("calibrated_sensor", sd["calibrated_sensor_token"]))
    return exact.compose(ego, calib)


def _ego_xyz(nusc, sd: Mapping[str, Any]) -> np.ndarray:
    return np.asarray(nusc.get("ego_pose", sd["ego_pose_token"])["translation"], np.float64)


def _camera_candidates(nusc, lidar_sd, max_dist: float) -> list[dict[str, Any]]:
    """CAM_FRONT sample_data of the sweep's sample and its neighbours (both ways along the
    camera chain) whose ego pose lies within ``max_dist`` metres of the sweep's ego pose."""
    sample = nusc.get("sample", lidar_sd["sample_token"])
    start = nusc.get("sample_data", sample["data"]["CAM_FRONT"])
    here = _ego_xyz(nusc, lidar_sd)
    out = []
    for direction in ("prev", "next"):
        sd = start if direction == "prev" else (
            nusc.get("sample_data", start["next"]) if start["next"] else None)
        while sd is not None and exact.norm(_ego_xyz(nusc, sd) - here) < max_dist:
            out.append(sd)
            sd = nusc.get("sample_data", sd[direction]) if sd[direction] else None
    return sorted(out, key=lambda s: s["timestamp"])


def _inside(root: Path, rel: str, table_dir: Path) -> Path:
    """``root / rel``, refusing a ``filename`` field that leaves the dataset root (an absolute
    path or ``..``): the prep reads only files of the dataset."""
    path = (root / rel).resolve()
    if Path(rel).is_absolute() or not path.is_relative_to(root.resolve()):
        raise InputError(table_dir / "sample_data.json",
                         f"filename {rel!r} points outside the dataset root {root}")
    return path


def _split_scenes(version: str) -> dict[str, str]:
    """scene name -> split, per the protocol: trainval trains, test tests, mini by its split."""
    from nuscenes.utils import splits

    if version == "v1.0-mini":
        return {**{s: "train" for s in splits.mini_train}, **{s: "test" for s in splits.mini_val}}
    return {}


def list_tasks(root: str | Path, versions: Sequence[str], conf: Mapping[str, Any], seed: int
               ) -> tuple[list[Task], dict[str, Any]]:
    """Tasks (one per kept LiDAR sweep) and listing statistics (scenes, night scenes, sweeps,
    sweeps without a camera in range)."""
    root = Path(root)
    tasks: list[Task] = []
    stats = {"scenes": 0, "night_scenes": 0, "sweeps": 0, "kept_sweeps": 0, "no_camera": 0}
    for version in versions:
        nusc = load_nuscenes(root, version)
        by_name = _split_scenes(version)
        default_split = "test" if version == "v1.0-test" else "train"
        for scene in sorted(nusc.scene, key=lambda s: s["name"]):
            stats["scenes"] += 1
            if "night" in scene["description"].lower():
                stats["night_scenes"] += 1
                continue
            split = by_name.get(scene["name"], default_split)
            first = nusc.get("sample", scene["first_sample_token"])
            chain = _chain(nusc, first["data"]["LIDAR_TOP"])
            stats["sweeps"] += len(chain)
            T_global_lidar = [_T_global_sensor(nusc, sd) for sd in chain]
            for i in range(0, len(chain), conf["sweep_step"]):
                sd = chain[i]
                cams = _camera_candidates(nusc, sd, conf["cam_max_dist"])
                if not cams:
                    stats["no_camera"] += 1
                    continue
                cam = cams[int(rng_for(seed, sd["token"], "camera").integers(len(cams)))]
                cam_cs = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
                T_cam_global = se3_inverse(_T_global_sensor(nusc, cam))
                offsets = [0] + [s * o for o in conf["accumulate_offsets"] for s in (-1, 1)]
                sweeps = [{"file": chain[i + o]["filename"],
                           "T_cam_lidar": exact.compose(T_cam_global,
                                                          T_global_lidar[i + o]).tolist()}
                          for o in offsets if 0 <= i + o < len(chain)]
                for rel in [cam["filename"]] + [sw["file"] for sw in sweeps]:
                    _inside(root, rel, table_dir=root / version)
                stats["kept_sweeps"] += 1
                tasks.append(Task(
                    f"{scene['name']}-{i:05d}", split,
                    {"root": str(root), "version": version, "scene": scene["name"],
                     "sweep_index": i,
                     "lidar_token": sd["token"], "cam_token": cam["token"],
                     "image": cam["filename"], "K": cam_cs["camera_intrinsic"],
                     "sweeps": sweeps}))
    order = {"train": 0, "test": 1}
    tasks.sort(key=lambda t: (order[t.split], t.task_id))
    return tasks, stats


def read_sweep(path: str | Path) -> np.ndarray:
    """A LIDAR_TOP ``.pcd.bin`` through the devkit, as (N, 4) x, y, z, intensity."""
    from nuscenes.utils.data_classes import LidarPointCloud

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "missing LiDAR sweep")
    size = path.stat().st_size
    if size == 0 or size % 20:
        raise InputError(path, f"corrupt LiDAR sweep: {size} bytes is not a positive multiple of "
                               "20 (5 float32 per point)")
    try:
        pts = LidarPointCloud.from_file(str(path)).points.T
    except OSError as e:
        raise InputError(path, f"cannot read ({e.strerror})") from None
    if not np.isfinite(pts).all():
        raise InputError(path, "NaN or Inf in the LiDAR sweep")
    return pts


def process_sample(task: Task, params: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The pair of one kept sweep; see the module docstring."""
    pl = task.payload
    root = Path(pl["root"])
    bx, by = params["ego_box"]
    clouds, intens = [], []
    for sweep in pl["sweeps"]:
        pts = read_sweep(root / sweep["file"])
        keep = ~((np.abs(pts[:, 0]) < bx) & (np.abs(pts[:, 1]) < by))
        clouds.append(transform_points(np.asarray(sweep["T_cam_lidar"]), pts[keep, :3]
                                       .astype(np.float64)))
        intens.append(pts[keep, 3] / 255.0)
    raw = np.concatenate(clouds)
    raw_int = np.concatenate(intens).astype(np.float32)
    if len(raw) == 0:
        raise Filtered(f"fewer than {params['min_points']} points after voxels")
    pts_cam = voxel_downsample(raw, params["voxel_size"])
    if len(pts_cam) < params["min_points"]:
        raise Filtered(f"fewer than {params['min_points']} points after voxels")
    image, K_img = prepare_image(read_image(root / pl["image"]), np.asarray(pl["K"]), params,
                                  task.split, top_crop=params["top_crop"])
    uv, z = project(K_img, pts_cam)
    if in_image_mask(uv, z, image.shape[1], image.shape[0]).sum() <= params["min_in_image"]:
        raise Filtered(f"{params['min_in_image']} or fewer points in the image")
    pair_id = f"nuscenes/{pl['lidar_token']}/{pl['cam_token']}"
    keep = sample_fixed(len(pts_cam), params["num_points"], rng_for(params["seed"], pair_id,
                                                                    "sample"))
    pts_cam = pts_cam[keep]
    pert = perturb_pair(pair_id, params["seed"], pts_cam, np.zeros_like(pts_cam),
                        params["max_translation"])
    return [{
        "pair_id": pair_id,
        "image": image,
        "K": K_img,
        "intensity": nearest_intensity(pts_cam, raw, raw_int).astype(np.float32),
        **pert,
        "source": {"dataset": "nuscenes", "version": pl["version"], "scene": pl["scene"],
                   "sweep_index": pl["sweep_index"], "lidar": pl["sweeps"][0]["file"],
                   "image": pl["image"],
                   "num_sweeps": len(pl["sweeps"])},
    }]


def prepare(
    root: str | Path,
    out: str | Path,
    versions: Sequence[str] = ("v1.0-mini",),
    preset: str = "nuscenes",
    seed: int = 0,
    workers: int | None = None,
    num_shards: int = 1,
    shard_index: int = 0,
    overwrite: bool = False,
    allow_skips: bool = False,
    overrides: Sequence[str] = (),
    verify: str = "quick",
    retry_skips: bool = False,
    dataset_name: str = "nuscenes",
) -> PrepResult:
    """Prepare nuScenes releases into ``out/{train,test}.h5`` (see the module docstring).

    Args:
        versions: releases to read; v1.0-trainval goes to train, v1.0-test to test, and
            v1.0-mini is split by the devkit's mini_train / mini_val scene lists.
    """
    conf = load_preset(preset, overrides)
    root = Path(root).resolve()
    if not root.is_dir():
        raise InputError(root, "no such folder")
    tasks, stats = list_tasks(root, versions, conf_to_dict(conf), seed)
    if not tasks:
        raise InputError(root, f"no usable LiDAR sweeps in {', '.join(versions)} ({stats})")
    return run_preset_prep(
        process_sample, tasks, out, conf, seed=seed, root=root, dataset_name=dataset_name,
        inputs={"root": str(root), "versions": list(versions), **stats},
        extra_params={"versions": list(versions)}, workers=workers, num_shards=num_shards,
        shard_index=shard_index, overwrite=overwrite, allow_skips=allow_skips,
        verify=verify, retry_skips=retry_skips)
