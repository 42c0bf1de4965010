#!/usr/bin/env python
"""Prepare KITTI odometry (or synthetic data in its layout) into HDF5 pairs.

    python prep/kitti.py --root RAW --out OUT [--preset kitti] [--sequences 09 10]
        [--num-points 40960] [--seed 0] [--workers N] [--num-shards K --shard-index I]
        [--overwrite] [--allow-skips] [key=value ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from corri2p.errors import cli_errors


@cli_errors
def main(argv: list[str] | None = None) -> Path:
    from corri2p.data.cli import add_prep_args, prep_kwargs, report
    from corri2p.data.kitti import prepare

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    add_prep_args(p, preset="kitti", dataset="kitti")
    p.add_argument("--sequences", nargs="+", help="only these sequences (default: all present)")
    p.add_argument("--num-points", type=int, help="override the preset's point count")
    args = p.parse_args(argv)
    kwargs = prep_kwargs(args)
    if args.num_points:
        kwargs["overrides"].append(f"num_points={args.num_points}")
    result = prepare(args.root, args.out, sequences=args.sequences, **kwargs)
    report(result)
    return result.out


if __name__ == "__main__":
    from corri2p.isa import exec_with_isa

    exec_with_isa()  # CORRI2P_ISA=avx2: again, on fixed code paths (docs/REPRODUCIBILITY.md)
    main()
