"""Train a method: ``python benchmark/train.py --method corri2p --data OUT [--profile cpu|paper]
[--resume] [--out DIR] [key=value ...]``; under ``torchrun --nproc_per_node N`` it trains with
DistributedDataParallel. Prints the run folder."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from corri2p.errors import cli_errors  # noqa: E402
from corri2p.train import PROFILES, build_train_conf, train  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--method", default="corri2p")
    p.add_argument("--data", required=True, help="folder with train.h5 and test.h5")
    p.add_argument("--profile", default="paper", choices=PROFILES)
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--out", default=None, help="run folder (default outputs/train/<name>)")
    p.add_argument("overrides", nargs="*", help="config overrides key=value (e.g. epochs=3)")
    return p.parse_args(argv)


@cli_errors
def main(argv: list[str] | None = None) -> Path:
    args = parse_args(argv)
    overrides = [f"data={args.data}", *args.overrides]
    if args.out:
        overrides.append(f"out={args.out}")
    if args.resume:
        overrides.append("resume=true")
    conf = build_train_conf(args.method, args.profile, overrides)
    run_dir = train(conf)
    print(run_dir)
    return run_dir


if __name__ == "__main__":
    main()
