#!/usr/bin/env python
"""The main job: prepare, train or reuse, predict, score and write the leaderboards.

    python benchmark/run.py [--preset NAME|FILE.yaml] [--methods all|NAMES|GROUPS]
        [--dataset synth-kitti|synth-nuscenes|kitti|nuscenes] [--data OUT] [--raw ROOT]
        [--profile cpu|paper] [--method-dir DIR ...] [--overwrite] [--overwrite-eval]
        [key=value ...]
    python benchmark/run.py --list-methods [--method-dir DIR ...]
    python benchmark/run.py --explain KEY [the run's options and key=value ...]

Every option is a key of the bench config (corri2p.bench.harness.BenchConf): the flags are
short forms of `methods=...`, `dataset=...`; any key can be given as key=value, e.g.
`jobs=1`, `max_test_pairs=8`, `net.corri2p.epochs=80` (a network's training config),
`method.corri2p.solver=pnp_default` (a method's pipeline options). Presets live in
corri2p/configs/bench/ (default, nuscenes, long-2000, long-4000). A mistyped key or a value
out of range fails before any work, naming the key. `--explain KEY` prints the value the run
would use for KEY (`jobs`, `net.corri2p.lr`, `method.corri2p.solver`) and every layer that set
it, and runs nothing (docs/METHODS.md "Where a value comes from"). Groups: table1, table2,
table3, table4, table5, fig7, ablations, all.

A run adds its rows to the leaderboard folder (default leaderboards/<dataset>) and keeps every
other row there: `replace=true` removes the rows of methods it does not run, and
`benchmark/leaderboard.py remove DIR NAME` removes one. A row whose results did not change
keeps its recorded timings (`timings=update` records this run's), so a rerun that moves no
result rewrites no file.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from corri2p.errors import Corri2pError, cli_errors

# flag -> bench key (flags left out keep the config's value: one source for every default)
FLAGS = {"methods": "methods", "dataset": "dataset", "data": "data", "raw": "raw",
         "profile": "profile", "synth_size": "synth_size", "seed": "seed",
         "workers": "workers", "device": "device", "jobs": "jobs",
         "max_test_pairs": "max_test_pairs", "leaderboards": "leaderboards",
         "outputs": "outputs"}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--preset", default="", help="bench preset name or YAML file")
    p.add_argument("--methods", nargs="+", help="names and/or groups")
    p.add_argument("--list-methods", action="store_true", help="list methods and groups, exit")
    p.add_argument("--explain", metavar="KEY", help="print KEY's value and the layers that set "
                                                    "it (jobs, net.NET.KEY, method.NAME.OPTION)"
                                                    ", exit")
    p.add_argument("--method-dir", action="append", default=[], type=Path,
                   help="a folder of method configs of your own (repeatable)")
    p.add_argument("--dataset", help="synth-kitti | synth-nuscenes | kitti | nuscenes")
    p.add_argument("--data", type=Path, help="a prepared folder (train.h5, test.h5)")
    p.add_argument("--raw", type=Path, help="raw dataset root (for kitti / nuscenes)")
    p.add_argument("--profile", help="cpu | paper")
    p.add_argument("--synth-size", help="tiny | bench")
    p.add_argument("--seed", type=int)
    p.add_argument("--workers", type=int, help="prep worker processes")
    p.add_argument("--device")
    p.add_argument("--jobs", type=int, help="networks trained / methods predicted at once")
    p.add_argument("--max-test-pairs", type=int, help="0: every test pair")
    p.add_argument("--overwrite", action="store_true", help="retrain and re-predict everything")
    p.add_argument("--overwrite-eval", action="store_true", help="re-predict and re-score")
    p.add_argument("--trust-unverified", action="store_true",
                   help="run on a --data folder that has no prep manifest to verify it by")
    p.add_argument("--leaderboards", type=Path, help="default leaderboards/<dataset>")
    p.add_argument("--outputs", type=Path, help="default outputs/")
    p.add_argument("overrides", nargs="*", help="key=value (net.<network>.<key>=v, "
                                                "method.<name>.<option>=v, jobs=1, ...)")
    return p


@cli_errors
def main(argv: list[str] | None = None) -> Path | None:
    args = parser().parse_args(argv)
    if args.list_methods:
        from corri2p.catalog import describe_methods, read_configs
        from corri2p.report.rows import method_display

        labels = {k: v.get("label", k) for k, v in method_display().items()}
        print(describe_methods(read_configs(args.method_dir), labels=labels))
        return None
    from corri2p.bench.harness import build_bench_conf
    from corri2p.report import run_and_report

    # overrides written right after --methods land in its list: take them back
    methods = args.methods or []
    overrides = [m for m in methods if "=" in m] + list(args.overrides)
    args.methods = [m for m in methods if "=" not in m] or None
    if methods and not args.methods:
        raise Corri2pError("--methods: name at least one method or group (see --list-methods)")
    bad = [o for o in overrides if "=" not in o]
    if bad:
        raise Corri2pError(f"{bad[0]!r}: not a key=value override")
    values = {key: str(v) if isinstance(v, Path) else v
              for flag, key in FLAGS.items() if (v := getattr(args, flag)) is not None}
    if args.method_dir:
        values["method_dirs"] = [str(d) for d in args.method_dir]
    if args.overwrite:
        values["overwrite"] = True
    if args.overwrite_eval:
        values["overwrite_eval"] = True
    if args.trust_unverified:
        values["trust_unverified"] = True
    if args.explain:
        from corri2p.bench.explain import explain

        print(explain(args.explain, args.preset, overrides, **values))
        return None
    conf = build_bench_conf(args.preset, overrides, **values)
    out = run_and_report(conf)
    print(f"leaderboards written to {out}")
    return out


if __name__ == "__main__":
    from corri2p.isa import exec_with_isa

    exec_with_isa()  # CORRI2P_ISA=avx2: again, on fixed code paths (docs/REPRODUCIBILITY.md)
    main()
