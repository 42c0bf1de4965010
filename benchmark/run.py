#!/usr/bin/env python
"""The main job: prepare, train or reuse, predict, score and write the leaderboards.

    python benchmark/run.py --methods all|NAMES|GROUPS [--dataset synth-kitti|synth-nuscenes|
        kitti|nuscenes] [--data OUT] [--raw ROOT] [--profile cpu|paper] [--overwrite]
        [--overwrite-eval] [--device cpu|cuda] [net.<network>.<key>=value ...]
        [method.<name>.<option>=value ...]
    python benchmark/run.py --list-methods

With only --methods all it runs on the embedded synthetic KITTI data, generating and preparing
it first if absent. Groups: table1, table2, table3, table4, table5, fig7, ablations, all.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path[0] = str(Path(__file__).resolve().parent.parent)

from corri2p.errors import Corri2pError, cli_errors  # noqa: E402


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--methods", nargs="+", default=["all"], help="names and/or groups")
    p.add_argument("--list-methods", action="store_true", help="list methods and groups, exit")
    p.add_argument("--dataset", default="synth-kitti",
                   choices=["synth-kitti", "synth-nuscenes", "kitti", "nuscenes"])
    p.add_argument("--data", type=Path, help="a prepared folder (train.h5, test.h5)")
    p.add_argument("--raw", type=Path, help="raw dataset root (for kitti / nuscenes)")
    p.add_argument("--profile", default="cpu", choices=["cpu", "paper"])
    p.add_argument("--synth-size", default="bench", choices=["tiny", "bench"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="prep worker processes")
    p.add_argument("--device", default="cpu")
    p.add_argument("--jobs", type=int, default=2,
                   help="networks trained / methods predicted at once (processes)")
    p.add_argument("--max-test-pairs", type=int, default=0, help="0: every test pair")
    p.add_argument("--overwrite", action="store_true", help="retrain and re-predict everything")
    p.add_argument("--overwrite-eval", action="store_true", help="re-predict and re-score")
    p.add_argument("--leaderboards", type=Path, help="default leaderboards/<dataset>")
    p.add_argument("--outputs", type=Path, help="default outputs/")
    p.add_argument("overrides", nargs="*", help="net.<network>.<key>=v, method.<name>.<opt>=v")
    return p


@cli_errors
def main(argv: list[str] | None = None) -> Path | None:
    args = parser().parse_args(argv)
    if args.list_methods:
        from corri2p.methods import describe_methods

        print(describe_methods())
        return None
    from corri2p.bench.harness import BenchConf, parse_overrides, run_benchmark

    # overrides written right after --methods land in its list: take them back
    overrides = [m for m in args.methods if "=" in m] + list(args.overrides)
    args.methods = [m for m in args.methods if "=" not in m]
    if not args.methods:
        raise Corri2pError("--methods: name at least one method or group (see --list-methods)")
    net, meth = parse_overrides(overrides)
    conf = BenchConf(methods=args.methods, dataset=args.dataset, profile=args.profile,
                     data=str(args.data or ""), raw=str(args.raw or ""),
                     synth_size=args.synth_size, seed=args.seed, workers=args.workers,
                     device=args.device, jobs=args.jobs, overwrite=args.overwrite,
                     overwrite_eval=args.overwrite_eval, max_test_pairs=args.max_test_pairs,
                     leaderboards=str(args.leaderboards or ""), outputs=str(args.outputs or ""),
                     net_overrides=net, method_overrides=meth)
    out = run_benchmark(conf)
    print(f"leaderboards written to {out}")
    return out


if __name__ == "__main__":
    main()
