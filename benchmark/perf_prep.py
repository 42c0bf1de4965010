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
from corri2p.settings import leaderboards_dir, raw_dir


def _time_prep(root: Path, preset: str, workers: int, overrides: list[str]) -> tuple[float, int]:
    out = Path(tempfile.mkdtemp(prefix="perf-prep-"))
    try:
        t0 = time.perf_counter()
        result = kitti.prepare(root, out / "o", preset=preset, workers=workers,
                               overrides=overrides, allow_skips=True)
        return time.perf_counter() - t0, result.counts.get("train", 0) + result.counts.get(
            "test", 0)
    finally:
        shutil.rmtree(out, ignore_errors=True)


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
        base = None
        for w in args.workers:
            seconds, pairs = _time_prep(root, preset, w, [])
            fps = frames / seconds
            base = base or fps
            rows.append({"preset": kitti.preset_name(kitti.load_preset(preset)),
                         "workers": w, "frames": frames, "pairs": pairs,
                         "seconds": round(seconds, 2), "frames_per_s": round(fps, 2),
                         "frames_per_s_per_worker": round(fps / w, 2),
                         "speedup_vs_1_worker": round(fps / base, 2),
                         "cpus": os.cpu_count()})
            print(rows[-1])
    df = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    df.to_csv(args.out / "prep.csv", index=False)
    md = ("# KITTI prep speed (synthetic KITTI, wall clock incl. pool start and assembly)\n\n"
          + df.to_markdown(index=False) + "\n")
    (args.out / "prep.md").write_text(md)
    return args.out / "prep.csv"
