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
    rows = []
    for preset in args.presets:
        base = base_proc = None
        for w in args.workers:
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
          "in one on this machine in the same run (its 2 vCPUs do not scale linearly; "
          "1.5-1.85x seen); the prep's memory-heavy steps (KD-trees, normals, array copies) "
          "scale less.\n\n"
          + df.to_markdown(index=False) + "\n")
    (args.out / "prep.md").write_text(md)
    return args.out / "prep.csv"
