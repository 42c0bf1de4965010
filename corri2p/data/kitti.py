"""KITTI odometry prep: raw sequences to cached HDF5 pairs (``docs/FORMAT.md``).

Per frame (one scan shared by two pairs, image_2 with P2 and image_3 with P3):
read the scan, voxel-downsample it in the velodyne frame, take each voxel point's intensity from
the nearest raw point, estimate normals (hybrid KD search, oriented to +z of the velodyne
frame), sample the preset's number of points, move them into camera i by
``T_cami_velo = T_i @ Tr``, resize the image (K with it), crop it (centred; train images keep a
margin for random crops), and apply the seeded ground-plane perturbation.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import exact
from ..errors import InputError
from ..geometry import (
    in_image_mask,
    project,
    rng_for,
    se3_from_Rt,
    transform_points,
)
from .cloud import estimate_normals, nearest_intensity, perturb_pair, sample_fixed, voxel_downsample
from .engine import PrepResult, Task, run_preset_prep
from .image import prepare_image, read_image
from .presets import load_preset

__all__ = [
    "TRAIN_SEQUENCES",
    "TEST_SEQUENCES",
    "read_calib",
    "camera_from_projection",
    "read_scan",
    "list_tasks",
    "process_frame",
    "prepare",
]

TRAIN_SEQUENCES = [f"{i:02d}" for i in range(0, 9)]
TEST_SEQUENCES = ["09", "10"]
CAMERAS = {"image_2": "P2", "image_3": "P3"}


def read_calib(path: str | Path) -> dict[str, np.ndarray]:
    """Parse a KITTI odometry ``calib.txt``: ``P0..P3`` and ``Tr`` as 3x4 arrays.

    Raises :class:`InputError` naming the file for a missing key or a malformed line.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "missing calibration file")
    calib: dict[str, np.ndarray] = {}
    try:
        text = path.read_text(errors="replace")
    except OSError as e:
        raise InputError(path, f"cannot read ({e.strerror})") from None
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        key, sep, values = line.partition(":")
        if not sep:
            raise InputError(path, f"line {lineno}: expected 'KEY: 12 numbers'")
        try:
            numbers = np.array([float(v) for v in values.split()], dtype=np.float64)
        except ValueError:
            raise InputError(path, f"line {lineno} ({key.strip()}): not a list of numbers"
                             ) from None
        if numbers.size != 12 or not np.all(np.isfinite(numbers)):
            raise InputError(path, f"line {lineno} ({key.strip()}): expected 12 finite numbers, "
                                   f"got {numbers.size}")
        calib[key.strip()] = numbers.reshape(3, 4)
    for key in ("P2", "P3", "Tr"):
        if key not in calib:
            raise InputError(path, f"no {key} entry")
    return calib


def camera_from_projection(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``K_i`` and the pure translation ``T_i`` (camera i from rectified camera 0) of a 3x4
    projection: ``tz = P[2,3]``, ``tx = (P[0,3] - cx tz)/fx``, ``ty = (P[1,3] - cy tz)/fy``."""
    K = P[:3, :3].copy()
    tz = P[2, 3]
    tx = (P[0, 3] - K[0, 2] * tz) / K[0, 0]
    ty = (P[1, 3] - K[1, 2] * tz) / K[1, 1]
    return K, se3_from_Rt(np.eye(3), [tx, ty, tz])


def read_scan(path: str | Path) -> np.ndarray:
    """A velodyne scan as (N, 4) float32 ``x, y, z, intensity``; NaN/Inf rows are an error."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "missing scan")
    size = path.stat().st_size
    if size == 0:
        raise InputError(path, "empty scan (0 bytes)")
    if size % 16:
        raise InputError(path, f"truncated scan: {size} bytes is not a multiple of 16 "
                               "(4 float32 per point)")
    try:
        scan = np.fromfile(path, dtype=np.float32).reshape(-1, 4)
    except OSError as e:
        raise InputError(path, f"cannot read ({e.strerror})") from None
    bad = ~np.isfinite(scan).all(axis=1)
    if bad.any():
        raise InputError(path, f"{int(bad.sum())} of {len(scan)} points are NaN or Inf")
    return scan


def _check_layout(root: Path) -> Path:
    seq_dir = root / "sequences"
    if not root.is_dir():
        raise InputError(root, "no such folder")
    if not seq_dir.is_dir():
        raise InputError(root, "not a KITTI odometry layout (no sequences/ folder)")
    return seq_dir


def list_tasks(root: str | Path, sequences: Sequence[str] | None = None) -> list[Task]:
    """One task per frame of the requested (or all present) sequences, train (00-08) first."""
    root = Path(root)
    seq_dir = _check_layout(root)
    present = sorted(p.name for p in seq_dir.iterdir() if (p / "velodyne").is_dir())
    if sequences:
        wanted = [f"{int(s):02d}" if str(s).isdigit() else str(s) for s in sequences]
        absent = [s for s in wanted if s not in present]
        if absent:
            raise InputError(seq_dir, f"sequence(s) {', '.join(absent)} not present "
                                      f"(found: {', '.join(present) or 'none'})")
    else:
        wanted = [s for s in present if s in TRAIN_SEQUENCES + TEST_SEQUENCES]
    if not wanted:
        raise InputError(root, "not a KITTI odometry layout (no sequences/XX/velodyne folders)")
    tasks = []
    for seq in sorted(wanted):
        split = "test" if seq in TEST_SEQUENCES else "train"
        calib = seq_dir / seq / "calib.txt"
        for scan in sorted((seq_dir / seq / "velodyne").glob("*.bin")):
            tasks.append(Task(f"{seq}-{scan.stem}", split,
                              {"seq": seq, "frame": scan.stem, "root": str(root),
                               "calib": str(calib)}))
    if not tasks:
        raise InputError(seq_dir, "no velodyne/*.bin scans in the selected sequences")
    return tasks


def process_frame(task: Task, params: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Both pairs (image_2, image_3) of one KITTI frame; see the module docstring."""
    pl = task.payload
    seq_dir = Path(pl["root"]) / "sequences" / pl["seq"]
    calib = read_calib(pl["calib"])
    scan_path = seq_dir / "velodyne" / f"{pl['frame']}.bin"
    scan = read_scan(scan_path)
    if len(scan) < 10:
        raise InputError(scan_path, f"only {len(scan)} points")
    pts = voxel_downsample(scan[:, :3], params["voxel_size"])
    intensity = nearest_intensity(pts, scan[:, :3], scan[:, 3]).astype(np.float32)
    if params["normals"]:
        normals = estimate_normals(pts, params["normal_radius"], params["normal_max_nn"])
    else:
        normals = np.zeros_like(pts)
    Tr = np.vstack([calib["Tr"], [0, 0, 0, 1]])
    seed = params["seed"]
    pairs = []
    for cam, pkey in CAMERAS.items():
        pair_id = f"kitti/{pl['seq']}/{pl['frame']}/{cam}"
        img_path = seq_dir / cam / f"{pl['frame']}.png"
        K, T_i = camera_from_projection(calib[pkey])
        T_cam_velo = exact.compose(T_i, Tr)
        image, K_img = prepare_image(read_image(img_path), K, params, task.split)
        keep = sample_fixed(len(pts), params["num_points"], rng_for(seed, pair_id, "sample"))
        pts_cam = transform_points(T_cam_velo, pts[keep])
        uv, z = project(K_img, pts_cam)
        if not in_image_mask(uv, z, image.shape[1], image.shape[0]).any():
            raise InputError(scan_path, f"no points in front of the camera project into {cam}")
        pert = perturb_pair(pair_id, seed, pts_cam,
                            exact.matmul(normals[keep], T_cam_velo[:3, :3].T),
                            params["max_translation"])
        pairs.append({
            "pair_id": pair_id,
            "image": image,
            "K": K_img,
            "intensity": intensity[keep],
            **pert,
            "source": {"dataset": "kitti", "sequence": pl["seq"], "frame": pl["frame"],
                       "camera": cam, "scan": str(scan_path.relative_to(pl["root"]))},
        })
    return pairs


def prepare(
    root: str | Path,
    out: str | Path,
    preset: str = "kitti",
    sequences: Sequence[str] | None = None,
    seed: int = 0,
    workers: int | None = None,
    num_shards: int = 1,
    shard_index: int = 0,
    overwrite: bool = False,
    allow_skips: bool = False,
    overrides: Sequence[str] = (),
    verify: str = "quick",
    retry_skips: bool = False,
    dataset_name: str = "kitti",
) -> PrepResult:
    """Prepare KITTI odometry (or synthetic data in its layout) into ``out/{train,test}.h5``.

    Args:
        root: the odometry root (holding ``sequences/`` and ``poses/``).
        out: output folder.
        preset: a prep preset name (``kitti``, ``kitti-cpu``) with ``key=value`` overrides.
        sequences: restrict to these sequences; default all present of 00-10.
        seed: seeds the point sampling and the random transforms of every pair.
        workers: processes (0: in this process; None: one per CPU core).
        num_shards, shard_index: split the frames for an array job; merge by a rerun without.
    """
    conf = load_preset(preset, overrides)
    root = Path(root).resolve()
    tasks = list_tasks(root, sequences)
    inputs = {"root": str(root), "sequences": sorted({t.payload["seq"] for t in tasks}),
              "frames": len(tasks)}
    return run_preset_prep(
        process_frame, tasks, out, conf, seed=seed, root=root, dataset_name=dataset_name,
        inputs=inputs, workers=workers, num_shards=num_shards, shard_index=shard_index,
        overwrite=overwrite, allow_skips=allow_skips,
        verify=verify, retry_skips=retry_skips)
