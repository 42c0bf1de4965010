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
import sys
from pathlib import Path

# run as a script, this folder is sys.path[0] and this file would shadow nuscenes-devkit's
# `nuscenes` package: drop the folder (corri2p itself comes from the install, `pip install -e .`)
if sys.path and Path(sys.path[0] or ".").resolve() == Path(__file__).resolve().parent:
    del sys.path[0]

from corri2p.errors import cli_errors  # noqa: E402


@cli_errors
def main(argv: list[str] | None = None) -> Path:
    from corri2p.data.cli import add_prep_args, prep_kwargs, report
    from corri2p.data.nuscenes import prepare

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    add_prep_args(p, preset="nuscenes", dataset="nuscenes")
    p.add_argument("--version", nargs="+", default=["v1.0-mini"],
                   choices=["v1.0-mini", "v1.0-trainval", "v1.0-test"])
    args = p.parse_args(argv)
    result = prepare(args.root, args.out, versions=args.version, **prep_kwargs(args))
    report(result)
    return result.out


if __name__ == "__main__":
    from corri2p.isa import exec_with_isa

    exec_with_isa()  # CORRI2P_ISA=avx2: again, on fixed code paths (docs/REPRODUCIBILITY.md)
    main()
