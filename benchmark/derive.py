#!/usr/bin/env python
"""Derive corrupted test sets from a prepared folder (docs/ROBUSTNESS.md): its test.h5 under a
corruption at a severity, frozen like it (its own test_set fingerprint, a manifest naming its
parent, the corruption and the severity; reused when already derived and verified).

    python benchmark/derive.py --data data/prepared/<folder> [--corruption NAME|FAMILY|all ...]
        [--severity 1 2 3] [--seed 0] [--root data/derived] [--overwrite]
    python benchmark/derive.py --list

The sets land in <root>/<prepared folder name>/<corruption>-s<severity>/; `benchmark/run.py
--preset robust` derives and scores them all.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from corri2p.errors import cli_errors


@cli_errors
def main(argv: list[str] | None = None) -> list[Path]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--data", type=Path, help="a prepared folder (with test.h5 and manifest.json)")
    p.add_argument("--corruption", nargs="+", default=["all"],
                   help="corruption names, families (pose, lidar, image, extrinsic) or all")
    p.add_argument("--severity", nargs="+", type=int, default=[1, 2, 3], choices=[1, 2, 3])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--root", type=Path, default=None, help="default: data/derived")
    p.add_argument("--overwrite", action="store_true", help="replace a folder of another set")
    p.add_argument("--list", action="store_true", help="list the corruptions and their levels")
    args = p.parse_args(argv)
    from corri2p.robust.corruptions import describe_corruptions, select_corruptions
    from corri2p.robust.derive import derive_all

    if args.list:
        print(describe_corruptions())
        return []
    if args.data is None:
        p.error("--data is required (or --list)")
    out = derive_all(args.data, select_corruptions(args.corruption), args.severity, args.seed,
                     args.root, args.overwrite)
    for folder in out:
        print(folder)
    return out


if __name__ == "__main__":
    from corri2p.isa import exec_with_isa

    exec_with_isa()  # CORRI2P_ISA=avx2: again, on fixed code paths (docs/REPRODUCIBILITY.md)
    main()
