"""Command-line arguments shared by the prep CLIs (``prep/kitti.py``, ``prep/nuscenes.py``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_prep_args", "prep_kwargs", "report"]


def add_prep_args(p: argparse.ArgumentParser, preset: str, dataset: str) -> None:
    """The arguments every prep step takes (root, out, preset, seed, parallelism, safety)."""
    p.add_argument("--root", required=True, type=Path, help=f"raw {dataset} root")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--preset", default=preset, help=f"prep preset ({preset}, {preset}-cpu)")
    p.add_argument("--seed", type=int, default=0,
                   help="seeds point sampling and the random transforms")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (0: run in this process; default: the library's, "
                        "one per CPU core)")
    p.add_argument("--num-shards", type=int, default=1, help="split the frames for an array job")
    p.add_argument("--shard-index", type=int, default=0,
                   help="this job's shard; rerun without --num-shards to merge")
    p.add_argument("--overwrite", action="store_true", help="replace different existing output")
    p.add_argument("--allow-skips", action="store_true",
                   help="exit 0 even if bad frames were skipped")
    p.add_argument("--verify", choices=["quick", "full"], default="quick",
                   help="check of a finished folder before reuse: quick (sizes, test files' "
                        "sha256, quick hash of train.h5) or full (every sha256)")
    p.add_argument("--dataset-name", default=dataset, help=argparse.SUPPRESS)
    p.add_argument("overrides", nargs="*", help="preset overrides, e.g. voxel_size=0.2")


def prep_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments of ``prepare(...)`` from the shared arguments."""
    return {"preset": args.preset, "seed": args.seed, "workers": args.workers,
            "num_shards": args.num_shards, "shard_index": args.shard_index,
            "overwrite": args.overwrite, "allow_skips": args.allow_skips,
            "overrides": list(args.overrides), "dataset_name": args.dataset_name,
            "verify": args.verify}


def report(result) -> None:
    if result.finished:
        print(f"wrote {result.out}: {result.counts} pairs, {len(result.skipped)} skipped, "
              f"{result.seconds:.1f} s")
