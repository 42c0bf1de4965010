"""Synthetic KITTI-odometry and nuScenes raw data, written in the real on-disk formats.

Procedural street scenes (:mod:`.scene`) rendered with open3d ray casting by a spinning LiDAR
(:mod:`.lidar`) and pinhole colour cameras (:mod:`.camera`); see ``docs/SYNTH.md``.

>>> generate_kitti("data/raw/synth-kitti", size="tiny")  # doctest: +SKIP
"""

from __future__ import annotations

import json
import shutil
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

from tqdm import tqdm

from ..errors import Corri2pError
from ..logs import get_logger
from ..safewrite import atomic_text
from .lidar import hdl32, hdl64
from .truth import render_object_ids, render_object_ids_nuscenes, update_meta

__all__ = ["generate_kitti", "generate_nuscenes", "incomplete", "kitti_parts",
           "render_object_ids", "render_object_ids_nuscenes", "SIZES", "MINI_SCENES"]

log = get_logger(__name__)


@dataclass(frozen=True)
class Size:
    """Default amounts of one named size (explicit arguments override them)."""

    kitti_frames: dict[str, int]
    kitti_az_step: float
    nus_scenes: int
    nus_sweeps: int
    nus_cam_hz: float
    nus_cam_scale: float


SIZES = {
    # tests: seconds; full image sizes, key-frame cameras rendered at half resolution
    "tiny": Size({"00": 3, "09": 3}, 0.2, 3, 40, 2.0, 0.5),
    # make bench: a few minutes on 2 cores, a few hundred KITTI pairs, 10 nuScenes scenes
    "bench": Size({"00": 100, "01": 50, "09": 40, "10": 40}, 0.2, 10, 100, 4.0, 0.5),
}

# Official v1.0-mini scene names (nuscenes.utils.splits): a day scene of mini_train, a day
# scene of mini_val and a night scene first, so that any N >= 3 covers both splits and nights.
MINI_SCENES = ("scene-0061", "scene-0103", "scene-1077", "scene-0553", "scene-0916",
               "scene-0655", "scene-1094", "scene-0757", "scene-0796", "scene-1100")
MINI_NIGHT = {"scene-1077", "scene-1094", "scene-1100"}


def _prepare_out(paths: list[Path], overwrite: bool) -> None:
    existing = [p for p in paths if p.exists()]
    if existing and not overwrite:
        raise Corri2pError(f"{existing[0]} exists: pass overwrite=True (--overwrite) to replace")
    for p in existing:
        shutil.rmtree(p) if p.is_dir() else p.unlink()


def _kitti_job(args) -> list[str]:
    from .kitti_writer import write_sequence

    root, seq, n, seed, az, ids_root, frames = args
    return write_sequence(root, seq, n, seed, hdl64(az), ids_root=ids_root, frames=frames)


def kitti_parts(counts: dict[str, int], workers: int, per_worker: int = 4, min_frames: int = 8,
                part_frames: int | None = None) -> list[tuple[str, range]]:
    """The (sequence, frames) jobs of a parallel KITTI generation, largest first: each
    sequence in near-equal parts of at most ``part_frames`` frames (default
    ``ceil(total / (per_worker * workers))``, at least ``min_frames``), so that no long
    sequence runs alone at the end, and few enough that the parts' scene rebuilds (about a
    second each) stay cheap."""
    total = sum(counts.values())
    cap = part_frames or max(min_frames, -(-total // (per_worker * max(1, workers))))
    parts = []
    for seq, n in counts.items():
        k = max(1, -(-n // cap))
        edges = [round(i * n / k) for i in range(k + 1)]
        parts += [(seq, range(a, b)) for a, b in zip(edges, edges[1:]) if b > a]
    return sorted(parts, key=lambda p: -len(p[1]))  # stable: same-size parts keep their order


def _kitti_parallel(out: Path, counts: dict[str, int], seed: int, az: float,
                    ids_root: Path | None, workers: int, part_frames: int | None,
                    bar: tqdm) -> None:
    """Write the sequences in parts (:func:`kitti_parts`) with ``workers`` processes; each
    sequence's ``poses/XX.txt`` is written as soon as its last part is (a failure cancels
    the parts not started and keeps the sequences done)."""
    parts = kitti_parts(counts, workers, part_frames=part_frames)
    left = {s: sum(1 for q, _ in parts if q == s) for s in counts}
    poses: dict[str, dict[int, list[str]]] = {s: {} for s in counts}
    (out / "poses").mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as ex:
        futures = {ex.submit(_kitti_job, (out, s, counts[s], seed, az, ids_root, fr)): (s, fr)
                   for s, fr in parts}
        try:
            for fut in as_completed(futures):
                s, fr = futures[fut]
                poses[s][fr.start] = fut.result()
                bar.update(len(fr))
                left[s] -= 1
                if not left[s]:  # its parts' pose lines, in frame order
                    lines = [ln for k in sorted(poses[s]) for ln in poses[s][k]]
                    atomic_text(out / "poses" / f"{s}.txt", "".join(lines))
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def generate_kitti(out: str | Path, sequences: tuple[str, ...] | list[str] | None = None,
                   frames: int | None = None, seed: int = 0, size: str = "bench",
                   az_step_deg: float | None = None, workers: int = 1,
                   ids_out: str | Path | None = None, overwrite: bool = False,
                   part_frames: int | None = None) -> Path:
    """Write a synthetic KITTI-odometry dataset under ``out`` and return ``out``.

    Args:
        sequences: two-digit sequence names (default: those of ``size``); 00-02 use KITTI's
            1241x376 calibration, 03 1242x375, 04 and later 1226x370.
        frames: frames per sequence (default: per sequence from ``size``).
        seed: the same seed gives byte-identical files.
        az_step_deg: LiDAR azimuth step (HDL-64E: 0.2; coarser gives fewer points, faster).
        workers: processes, each writing parts of sequences (:func:`kitti_parts`; the files
            do not depend on it).
        ids_out: optional folder for per-pixel and per-point object ids (tests).
        part_frames: frames a part of a parallel run (default: :func:`kitti_parts`'s).
    """
    sz = SIZES[size]
    out = Path(out)
    seqs = list(dict.fromkeys(sequences)) if sequences else list(sz.kitti_frames)
    counts = {s: frames if frames is not None else sz.kitti_frames.get(s, 50) for s in seqs}
    short = [s for s, n in counts.items() if n < 1]
    if short:
        raise Corri2pError(f"sequence {short[0]}: {counts[short[0]]} frames; a sequence needs "
                           "at least one")
    az = sz.kitti_az_step if az_step_deg is None else az_step_deg
    _prepare_out([out / "sequences" / s for s in seqs] + [out / "poses" / f"{s}.txt"
                                                           for s in seqs], overwrite)
    ids_root = Path(ids_out) if ids_out is not None else None
    update_meta(out, "sequences", {s: {"seed": seed, "frames": counts[s], "az_step_deg": az}
                                   for s in seqs}, format="kitti")
    t0 = time.perf_counter()
    with tqdm(total=sum(counts.values()), desc="synth kitti", unit="frame", disable=None) as bar:
        if workers <= 1:
            from .kitti_writer import write_sequence

            for s in seqs:
                write_sequence(out, s, counts[s], seed, hdl64(az), ids_root=ids_root,
                               progress=bar)
        else:
            _kitti_parallel(out, counts, seed, az, ids_root, workers, part_frames, bar)
    log.info("synth kitti: %d frames in %.1f s", sum(counts.values()), time.perf_counter() - t0)
    return out


def _static_tables() -> dict[str, list]:
    from .nuscenes_writer import token

    cats = ["human.pedestrian.adult", "vehicle.car", "vehicle.truck", "vehicle.bus.rigid",
            "vehicle.bicycle", "movable_object.barrier", "movable_object.trafficcone",
            "static_object.bicycle_rack"]
    attrs = ["vehicle.moving", "vehicle.parked", "vehicle.stopped", "pedestrian.moving",
             "pedestrian.standing", "cycle.with_rider", "cycle.without_rider"]
    vis = [("1", "v0-40"), ("2", "v40-60"), ("3", "v60-80"), ("4", "v80-100")]
    return {
        "category": [dict(token=token("category", c), name=c, description=f"synthetic {c}")
                     for c in cats],
        "attribute": [dict(token=token("attribute", a), name=a, description=f"synthetic {a}")
                      for a in attrs],
        "visibility": [dict(token=t, level=lv, description=f"visibility of the instance {lv}")
                       for t, lv in vis],
        "sensor": [dict(token=token("sensor", "LIDAR_TOP"), channel="LIDAR_TOP",
                        modality="lidar"),
                   dict(token=token("sensor", "CAM_FRONT"), channel="CAM_FRONT",
                        modality="camera")],
    }


_DYNAMIC = ("instance", "calibrated_sensor", "ego_pose", "log", "scene", "sample",
            "sample_data", "sample_annotation", "map")


def _scene_names(version: str, n: int) -> list[tuple[str, bool]]:
    if version.endswith("mini"):
        if n > len(MINI_SCENES):
            raise Corri2pError(f"{version} has {len(MINI_SCENES)} scenes, asked for {n}")
        return [(s, s in MINI_NIGHT) for s in MINI_SCENES[:n]]
    from nuscenes.utils import splits

    if version.endswith("test"):
        names = list(splits.test)
    else:  # alternate official train and val scenes so that both splits are present
        names = [x for pair in zip(splits.train, splits.val) for x in pair]
    return [(s, i % 4 == 3) for i, s in enumerate(names[:n])]


def _nus_job(args):
    from .nuscenes_writer import write_scene

    root, version, spec, seed, az, scale, ids_root = args
    tables = {k: [] for k in _DYNAMIC}
    write_scene(root, version, spec, seed, hdl32(az), tables, cam_scale=scale,
                ids_root=ids_root)
    return tables


def generate_nuscenes(out: str | Path, version: str = "v1.0-mini", scenes: int | None = None,
                      seed: int = 0, size: str = "bench", sweeps: int | None = None,
                      cam_hz: float | None = None, cam_scale: float | None = None,
                      az_step_deg: float = 1 / 3, workers: int = 1,
                      ids_out: str | Path | None = None, overwrite: bool = False) -> Path:
    """Write a synthetic nuScenes release (tables + samples/sweeps/maps) under ``out``.

    Args:
        version: ``v1.0-mini`` uses the official mini scene names (mini_train/mini_val, with
            the real night scenes 1077, 1094, 1100 at night); other versions take names from
            the official train/val (or test) split.
        scenes: number of scenes (default from ``size``); sweeps: LiDAR sweeps a scene (20 Hz,
            a key frame every 10th); cam_hz: CAM_FRONT rate (key frames at 2 Hz included);
        cam_scale: render the camera at this fraction of 1600x900 and upsample (1.0: exact).
        workers: processes, one scene each (results do not depend on it).
        ids_out: optional folder for per-pixel and per-point object ids (tests).
    """
    from .nuscenes_writer import SceneSpec

    sz = SIZES[size]
    out = Path(out)
    n = sz.nus_scenes if scenes is None else scenes
    specs = [SceneSpec(name, night, sweeps or sz.nus_sweeps, cam_hz or sz.nus_cam_hz, i)
             for i, (name, night) in enumerate(_scene_names(version, n))]
    _prepare_out([out / version, out / "samples", out / "sweeps", out / "maps",
                  out / "synth.json"], overwrite)
    scale = sz.nus_cam_scale if cam_scale is None else cam_scale
    ids_root = Path(ids_out) if ids_out is not None else None
    jobs = [(out, version, sp, seed, az_step_deg, scale, ids_root) for sp in specs]
    tables = _static_tables() | {k: [] for k in _DYNAMIC}
    t0 = time.perf_counter()
    with tqdm(total=len(specs), desc="synth nuscenes", unit="scene", disable=None) as bar:
        if workers <= 1:
            results = []
            for job in jobs:
                results.append(_nus_job(job))
                bar.update(1)
        else:
            with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as ex:
                results = []
                for r in ex.map(_nus_job, jobs):
                    results.append(r)
                    bar.update(1)
    log.info("synth nuscenes: %d scenes in %.1f s", len(specs), time.perf_counter() - t0)
    update_meta(out, "scenes", {sp.name: sp.n_sweeps for sp in specs}, format="nuscenes",
                version=version, seed=seed, cam_hz=specs[0].cam_hz if specs else None,
                cam_scale=scale, az_step_deg=az_step_deg)
    for r in results:
        for k, rows in r.items():
            tables[k].extend(rows)
    (out / version).mkdir(parents=True, exist_ok=True)
    for name, rows in tables.items():  # last, each whole or absent: :func:`incomplete`
        atomic_text(out / version / f"{name}.json", json.dumps(rows, indent=0))
    return out


def incomplete(root: str | Path) -> str | None:
    """Why the generated root ``root`` is not whole, or None when it is: a generation that
    was interrupted (killed, out of space) leaves files behind, and a run that took them for
    the dataset would prepare a fraction of it. Whole means: ``synth.json`` reads, and per
    KITTI sequence it names, ``poses/XX.txt`` holds a complete line per frame (it is written,
    whole, after the sequence's last frame); per nuScenes table, ``<version>/<table>.json``
    exists (the tables are written, each whole, after every scene)."""
    root = Path(root)
    try:
        meta = json.loads((root / "synth.json").read_text())
    except (OSError, ValueError) as e:
        return f"{root / 'synth.json'}: cannot be read ({e})"
    if not isinstance(meta, dict):
        return f"{root / 'synth.json'}: not a mapping"
    if meta.get("format") == "kitti":
        for seq, spec in sorted((meta.get("sequences") or {}).items()):
            path = root / "poses" / f"{seq}.txt"
            try:
                lines = path.read_text().count("\n")
            except OSError:
                return f"sequence {seq}: {path} is missing"
            frames = int(spec.get("frames", -1)) if isinstance(spec, dict) else -1
            if lines != frames:
                return f"sequence {seq}: {path} has {lines} poses of {frames} frames"
        return None
    if meta.get("format") == "nuscenes":
        version = str(meta.get("version", ""))
        for name in sorted(set(_static_tables()) | set(_DYNAMIC)):
            path = root / version / f"{name}.json"
            if not path.is_file():
                return f"{path} is missing"
        return None
    return f"{root / 'synth.json'}: unknown format {meta.get('format')!r}"
