#!/usr/bin/env python
"""Prepare nuScenes (or synthetic data in its layout) into HDF5 pairs via nuscenes-devkit.

    python prep/nuscenes.py --root RAW --out OUT [--version v1.0-mini | v1.0-trainval v1.0-test]
        [--preset nuscenes] [--seed 0] [--workers N] [--num-shards K --shard-index I]
        [--overwrite] [--allow-skips] [key=value ...]

v1.0-trainval goes to train.h5 and v1.0-test to test.h5; v1.0-mini alone is split by the
devkit's mini_train / mini_val scene lists.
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
    p.add_argument("--root", required=True, type=Path, help="nuScenes dataroot")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--version", nargs="+", default=["v1.0-mini"],
                   choices=["v1.0-mini", "v1.0-trainval", "v1.0-test"])
    p.add_argument("--preset", default="nuscenes", help="prep preset (nuscenes, nuscenes-cpu)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="worker processes (0: run in this process)")
    p.add_argument("--num-shards", type=int, default=1)
    p.add_argument("--shard-index", type=int, default=0)
    p.add_argument("--overwrite", action="store_true", help="replace different existing output")
    p.add_argument("--allow-skips", action="store_true",
                   help="exit 0 even if bad samples were skipped")
    p.add_argument("--dataset-name", default="nuscenes", help=argparse.SUPPRESS)
    p.add_argument("overrides", nargs="*", help="preset overrides, e.g. min_points=20000")
    return p


@cli_errors
def main(argv: list[str] | None = None) -> Path:
    from corri2p.data.nuscenes import prepare

    args = parser().parse_args(argv)
    result = prepare(args.root, args.out, versions=args.version, preset=args.preset,
                     seed=args.seed, workers=args.workers, num_shards=args.num_shards,
                     shard_index=args.shard_index, overwrite=args.overwrite,
                     allow_skips=args.allow_skips, overrides=args.overrides,
                     dataset_name=args.dataset_name)
    if result.finished:
        print(f"wrote {result.out}: {result.counts} pairs, {len(result.skipped)} samples skipped, "
              f"{result.seconds:.1f} s")
    return result.out


if __name__ == "__main__":
    main()
