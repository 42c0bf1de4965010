"""Train a method's network: ``python benchmark/train.py --method corri2p --data OUT
[--profile cpu|paper] [--role network|score_network] [--method-dir DIR] [--resume] [--out DIR]
[key=value ...]``; under ``torchrun --nproc_per_node N`` it trains with
DistributedDataParallel. Prints the run folder."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from corri2p.errors import Corri2pError, cli_errors  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--method", default="corri2p", help="a method (see benchmark/run.py "
                                                       "--list-methods)")
    p.add_argument("--data", required=True, help="folder with train.h5 and test.h5")
    p.add_argument("--profile", default="paper", help="paper | cpu")
    p.add_argument("--role", default="network", help="network | score_network")
    p.add_argument("--protocol", default=None,
                   help="corrected | official (default: the method's first protocol)")
    p.add_argument("--method-dir", action="append", default=[], help="method configs of yours")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--out", default=None, help="run folder (default outputs/train/<name>)")
    p.add_argument("overrides", nargs="*", help="config overrides key=value (e.g. epochs=3)")
    return p.parse_args(argv)


@cli_errors
def main(argv: list[str] | None = None) -> Path:
    from corri2p.methods import load_methods, network_train_conf
    from corri2p.train import train

    args = parse_args(argv)
    methods = load_methods(args.method_dir)
    if args.method not in methods:
        raise Corri2pError(f"--method: unknown method {args.method!r}; known: "
                           f"{', '.join(methods)}")
    method = methods[args.method]
    if args.protocol:
        method = method.under(args.protocol)
    if args.role not in method.networks():
        raise Corri2pError(f"--role: method {method.name} has no {args.role}")
    overrides = list(args.overrides)
    if args.out:
        overrides.append(f"out={args.out}")
    if args.resume:
        overrides.append("resume=true")
    conf = network_train_conf(method, args.profile, args.data, overrides, args.role)
    run_dir = train(conf, method.family)
    print(run_dir)
    return run_dir


if __name__ == "__main__":
    main()
