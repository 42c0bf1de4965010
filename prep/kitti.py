#!/usr/bin/env python
"""Prepare KITTI odometry (or synthetic data in its layout) into HDF5 pairs.

    python prep/kitti.py --root RAW --out OUT [--preset kitti] [--sequences 09 10]
        [--num-points 40960] [--seed 0] [--workers N] [--num-shards K --shard-index I]
        [--overwrite] [--allow-skips] [key=value ...]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

# the script folder must not shadow packages (prep/nuscenes.py vs nuscenes-devkit)
sys.path[0] = str(Path(__file__).resolve().parent.parent)

from corri2p.errors import cli_errors  # noqa: E402


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--root", required=True, type=Path, help="odometry root (sequences/, poses/)")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--preset", default="kitti", help="prep preset (kitti, kitti-cpu)")
    p.add_argument("--sequences", nargs="+", help="only these sequences (default: all present)")
    p.add_argument("--num-points", type=int, help="override the preset's point count")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="worker processes (0: run in this process)")
    p.add_argument("--num-shards", type=int, default=1)
    p.add_argument("--shard-index", type=int, default=0)
    p.add_argument("--overwrite", action="store_true", help="replace different existing output")
    p.add_argument("--allow-skips", action="store_true",
                   help="exit 0 even if bad frames were skipped")
    p.add_argument("--dataset-name", default="kitti", help=argparse.SUPPRESS)
    p.add_argument("overrides", nargs="*", help="preset overrides, e.g. voxel_size=0.2")
    return p


@cli_errors
def main(argv: list[str] | None = None) -> Path:
    from corri2p.data.kitti import prepare

    args = parser().parse_args(argv)
    overrides = list(args.overrides)
    if args.num_points:
        overrides.append(f"num_points={args.num_points}")
    result = prepare(args.root, args.out, preset=args.preset, sequences=args.sequences,
                     seed=args.seed, workers=args.workers, num_shards=args.num_shards,
                     shard_index=args.shard_index, overwrite=args.overwrite,
                     allow_skips=args.allow_skips, overrides=overrides,
                     dataset_name=args.dataset_name)
    if result.finished:
        print(f"wrote {result.out}: {result.counts} pairs, {len(result.skipped)} frames skipped, "
              f"{result.seconds:.1f} s")
    return result.out


if __name__ == "__main__":
    main()
