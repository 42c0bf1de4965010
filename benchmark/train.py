"""Train a method's network.

    python benchmark/train.py --method corri2p --data OUT [--profile cpu|paper]
        [--role network|score_network] [--protocol corrected|official] [--method-dir DIR]
        [--resume] [--out DIR] [key=value ...]
    python benchmark/train.py --explain KEY [--method ...] [--data OUT] [key=value ...]

The profile is `cpu` by default, as for benchmark/run.py (80x256 images, 4096 points, minutes
on 2 cores); `--profile paper` is the paper's (160x512, 40960 points, batch 24, 25 epochs): a
GPU's work, see "Resources" in README.md for its memory and time. Under `torchrun
--nproc_per_node N` it trains with DistributedDataParallel. Prints the run folder.
`--explain KEY` (`lr`, `model.feature_dim`, `loss.focal_weight`) prints the value KEY would
train with and every layer that set it (docs/METHODS.md "Where a value comes from"), and
trains nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from corri2p.errors import Corri2pError, cli_errors


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--method", default="corri2p", help="a method (see benchmark/run.py "
                                                       "--list-methods)")
    p.add_argument("--data", help="folder with train.h5 and test.h5 (required to train)")
    p.add_argument("--profile", default="cpu", help="cpu (default) | paper")
    p.add_argument("--role", default="network", help="network | score_network")
    p.add_argument("--protocol", default=None,
                   help="corrected | official (default: the method's first protocol)")
    p.add_argument("--method-dir", action="append", default=[], help="method configs of yours")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--out", default=None, help="run folder (default outputs/train/<name>)")
    p.add_argument("--explain", metavar="KEY", help="print KEY's value and the layers that set "
                                                    "it, exit")
    p.add_argument("overrides", nargs="*", help="config overrides key=value (e.g. epochs=3)")
    args = p.parse_args(argv)
    if args.data is None and not args.explain:
        p.error("the following arguments are required: --data")
    return args


@cli_errors
def main(argv: list[str] | None = None) -> Path | None:
    from corri2p.methods import load_methods, network_train_conf
    from corri2p.train import train

    args = parse_args(argv)
    methods = load_methods(args.method_dir)
    if args.method in methods.broken:
        raise Corri2pError(methods.broken[args.method])
    if args.method not in methods:
        from corri2p.errors import did_you_mean

        raise Corri2pError(f"--method: unknown method {args.method!r}"
                           f"{did_you_mean(args.method, methods)}; known: {', '.join(methods)}")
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
    if args.explain:
        from corri2p.methods.config import explain_train_key

        print(explain_train_key(method, args.profile, args.explain, args.data or "", overrides,
                                args.role))
        return None
    conf = network_train_conf(method, args.profile, args.data, overrides, args.role)
    test_file = Path(args.data) / conf.test_file
    if not test_file.is_file():
        raise Corri2pError(f"{test_file}: no test pair file (prepare the data with "
                           "prep/kitti.py or prep/nuscenes.py)")
    if not args.resume:  # the method's contract on one test pair, untrained, before training
        from corri2p.methods.predict import check_contract

        confs = {r: network_train_conf(method, args.profile, args.data, role=r)
                 for r in method.networks()}
        confs[args.role] = conf
        import torch

        device = conf.device if conf.device != "auto" else (
            "cuda" if torch.cuda.is_available() else "cpu")
        # the row checked, not scored: a network trained here may see another crop than the
        # test file's (a run of benchmark/run.py scores it, and checks that too)
        check_contract(method, confs, test_file, device=device, score=False)
    run_dir = train(conf, method.family)
    print(run_dir)
    return run_dir


if __name__ == "__main__":
    from corri2p.isa import exec_with_isa

    exec_with_isa()  # CORRI2P_ISA=avx2: again, on fixed code paths (docs/REPRODUCIBILITY.md)
    main()
