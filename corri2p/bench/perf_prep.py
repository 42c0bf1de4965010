"""``python benchmark/perf.py prep``: KITTI prep speed, frames per second per worker and the
scaling from 1 to 2 workers, on synthetic KITTI data; writes ``leaderboards/perf/prep.{csv,md}``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import pandas as pd

from corri2p.data import kitti
from corri2p.data.presets import load_preset, preset_name
from corri2p.errors import Corri2pError
from corri2p.settings import leaderboards_dir, raw_dir


def _time_prep(root: Path, preset: str, workers: int, overrides: list[str]) -> dict:
    out = Path(tempfile.mkdtemp(prefix="perf-prep-"))
    try:
        t0 = time.perf_counter()
        result = kitti.prepare(root, out / "o", preset=preset, workers=workers,
                               overrides=overrides, allow_skips=True)
        return {"seconds": time.perf_counter() - t0,
                "pairs": result.counts.get("train", 0) + result.counts.get("test", 0),
                "process_s": result.timings["process"],
                "assemble_s": result.timings["assemble"]}
    finally:
        shutil.rmtree(out, ignore_errors=True)


def _burn(n: int) -> int:
    s = 0
    for i in range(n):
        s += i * i
    return s


def machine_scaling(n: int = 15_000_000, repeats: int = 3) -> float:
    """The 1 -> 2 process speed-up of a pure CPU loop (median of ``repeats``), for reference."""
    import multiprocessing as mp
    import statistics

    out = []
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_burn, [10, 10])  # start the workers first
        for _ in range(repeats):
            t = time.perf_counter()
            _burn(n)
            t1 = time.perf_counter() - t
            t = time.perf_counter()
            pool.map(_burn, [n, n])
            out.append(2 * t1 / (time.perf_counter() - t))
    return statistics.median(out)


def step_times(root: Path, preset: str = "kitti", frames: int = 10) -> dict[str, float]:
    """Milliseconds per frame of each step of :func:`corri2p.data.kitti.process_frame` at
    ``preset`` (one thread, the first ``frames`` frames), plus the exact 30-nearest-neighbour
    query alone (scipy's cKDTree, the search inside normal estimation): the floor of any exact
    normal estimator with the protocol's neighbourhood."""
    from scipy.spatial import cKDTree

    from corri2p.data.cloud import estimate_normals, nearest_intensity, voxel_downsample
    from corri2p.data.image import read_image

    conf = load_preset(preset)
    tasks = kitti.list_tasks(root)[:frames]
    acc: dict[str, float] = {}

    def timed(name: str, fn, *a):
        t = time.perf_counter()
        out = fn(*a)
        acc[name] = acc.get(name, 0.0) + (time.perf_counter() - t) * 1e3 / len(tasks)
        return out

    voxels = 0
    for task in tasks:
        seq = Path(task.payload["root"]) / "sequences" / task.payload["seq"]
        frame = task.payload["frame"]
        scan = timed("read_scan", kitti.read_scan, seq / "velodyne" / f"{frame}.bin")
        pts = timed("voxel", voxel_downsample, scan[:, :3], conf.voxel_size)
        voxels += len(pts) / len(tasks)
        timed("intensity", nearest_intensity, pts, scan[:, :3], scan[:, 3])
        timed("normals_open3d", estimate_normals, pts, conf.normal_radius, conf.normal_max_nn)
        timed("knn_scipy", lambda q: cKDTree(q, balanced_tree=False, compact_nodes=False).query(
            q, k=conf.normal_max_nn, distance_upper_bound=conf.normal_radius), pts)
        for cam in kitti.CAMERAS:
            timed("png_decode", read_image, seq / cam / f"{frame}.png")
    return {"voxels_per_frame": round(voxels), **{k: round(v, 1) for k, v in acc.items()}}


def step_times_one_thread(root: Path, preset: str = "kitti", frames: int = 10
                          ) -> dict[str, float]:
    """:func:`step_times` in a spawned process with one OpenMP / BLAS / OpenCV thread, as a
    prep worker runs (open3d's normal estimation would otherwise use every core)."""
    from corri2p.data.engine import one_thread_pool

    with one_thread_pool(1) as pool:
        return pool.submit(step_times, root, preset, frames).result()


def main(argv: list[str] | None = None) -> Path:
    p = argparse.ArgumentParser(prog="perf.py prep", description=__doc__)
    p.add_argument("--root", type=Path, default=None,
                   help="KITTI-layout root (default: generate synthetic data)")
    p.add_argument("--frames", type=int, default=24, help="frames per sequence when generating")
    p.add_argument("--presets", nargs="+", default=["kitti", "kitti-cpu"])
    p.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    p.add_argument("--out", type=Path, default=leaderboards_dir() / "perf")
    args = p.parse_args(argv)

    root = args.root
    if root is None:
        from corri2p.synth import generate_kitti

        root = raw_dir("perf-synth-kitti")
        if not (root / "sequences").is_dir():
            generate_kitti(root, sequences=["00", "09"], frames=args.frames, seed=123)
    frames = len(kitti.list_tasks(root))
    # speed-ups and the per-frame total are against one worker, so one worker always runs first
    if min(args.workers) < 1:
        raise Corri2pError(f"--workers must be 1 or more, got {args.workers}")
    workers = sorted({1, *args.workers})
    rows = []
    for preset in args.presets:
        base = base_proc = None
        for w in workers:
            t = _time_prep(root, preset, w, [])
            fps = frames / t["seconds"]
            proc_fps = frames / t["process_s"]
            base = base or fps
            base_proc = base_proc or proc_fps
            rows.append({"preset": preset_name(load_preset(preset)),
                         "workers": w, "frames": frames, "pairs": t["pairs"],
                         "seconds": round(t["seconds"], 2), "frames_per_s": round(fps, 2),
                         "speedup_vs_1_worker": round(fps / base, 2),
                         "process_s": round(t["process_s"], 2),
                         "process_frames_per_s_per_worker": round(proc_fps / w, 2),
                         "process_speedup_vs_1_worker": round(proc_fps / base_proc, 2),
                         "assemble_s": round(t["assemble_s"], 2),
                         "cpus": os.cpu_count()})
            print(rows[-1])
    steps = step_times_one_thread(root, args.presets[0])
    preset0 = load_preset(args.presets[0])
    one = rows[0]  # the first preset with one worker (workers are sorted, 1 first)
    steps["frame_total"] = round(1e3 * one["process_s"] / one["frames"], 1)
    steps["rest"] = round(steps["frame_total"] - sum(
        v for k, v in steps.items() if k not in ("voxels_per_frame", "knn_scipy",
                                                 "frame_total")), 1)
    print("ms per frame by step:", steps)
    ceiling = machine_scaling()
    print(f"reference: a pure CPU loop scales {ceiling:.2f}x from 1 to 2 processes")
    df = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    df.to_csv(args.out / "prep.csv", index=False)
    md = ("# KITTI prep speed (synthetic KITTI)\n\n"
          "`seconds` / `frames_per_s`: the whole run (listing, pool start, frames, assembly); "
          "`process_*`: the frame-processing stage alone (the pool); `assemble_s`: writing the "
          "pair files from the staged frames (serial). One thread per worker.\n\n"
          f"For reference: a pure-Python CPU loop in 2 processes ran {ceiling:.2f}x as fast as "
          "in one on this machine in the same run (1.5-2.0x seen across runs; "
          "the 2 vCPUs are shared); the prep's memory-heavy steps (KD-trees, normals, array "
          "copies) scale less.\n\n"
          + df.to_markdown(index=False) + "\n\n"
          f"## Where a frame's time goes ({args.presets[0]} preset, ms per frame, one thread)\n\n"
          f"`knn_scipy` is the exact {preset0.normal_max_nn}-nearest-neighbour search within "
          f"{preset0.normal_radius} m alone "
          "(scipy's cKDTree, batched), the search inside normal estimation "
          "(`normals_open3d`, which searches the same neighbourhood, is faster still). "
          "`frame_total` is the frame time of the process stage (first row above); `rest` is "
          "what the listed steps leave of it (sampling and transforming both pairs, image "
          "resize, staging). At 8 frames/s a frame has 125 ms in all; in this run the steps "
          f"other than normal estimation took {steps['frame_total'] - steps['normals_open3d']:.0f}"
          " ms of a frame.\n\n"
          + pd.DataFrame([steps]).to_markdown(index=False) + "\n")
    pd.DataFrame([steps]).to_csv(args.out / "prep_steps.csv", index=False)
    (args.out / "prep.md").write_text(md)
    return args.out / "prep.csv"
