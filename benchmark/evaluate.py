#!/usr/bin/env python
"""Score a predictions file (any method, see docs/FORMAT.md) against the frozen test pairs,
and optionally put it on a leaderboard.

    python benchmark/evaluate.py --predictions FILE --data OUT [--out DIR]
    python benchmark/evaluate.py --predictions FILE --data OUT --name "My method"
        --submit leaderboards/<dataset> [--overwrite] [--trust-unverified]
    python benchmark/evaluate.py --compare A B --leaderboard leaderboards/<dataset> [--json F]

Without --submit it writes DIR/summary.json and DIR/per_pair.csv (DIR defaults to the
predictions file's folder) and prints the headline numbers of both averaging schemes. With
--submit it adds (or, with --overwrite, replaces) the row "My method" in every table of that
leaderboard its fields allow (Table I from T_est alone; overlap and matching tables when those
fields are present), records it in submissions.json and rewrites the tables. A file made on
another test set (its test_set attribute) is refused, and so is a test file whose recorded
test_set attribute disagrees with its pairs and poses (changed after the prep). A prepared
folder is verified against its manifest first (as benchmark/run.py does); a folder or test file
without one is refused unless --trust-unverified says it is meant.

With --compare it compares two rows of a leaderboard folder (methods, e.g. corri2p and
grid_cls_epnp@official, or submissions, by name) on their common test pairs: per success
threshold the difference of their rates with a paired bootstrap 95 % interval, and an exact
McNemar test on the pairs where they disagree (corri2p.metrics.paired).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from corri2p.errors import Corri2pError, InputError, cli_errors


def _print_summary(path: Path, summary: dict) -> None:
    s, a = summary["paper"], summary["all_pairs"]
    print(f"{path}: {summary['n_pairs']} test pairs, {summary['n_missing']} missing or failed")
    print(f"  successful pairs (RTE<5 m, RRE<10 deg, {s['success_rate']:.1%}): "
          f"RTE {s['rte_mean']:.2f} +- {s['rte_std']:.2f} m, "
          f"RRE {s['rre_mean']:.2f} +- {s['rre_std']:.2f} deg")
    print(f"  all pairs: RTE {a['rte_mean']:.2f} +- {a['rte_std']:.2f} m, "
          f"RRE {a['rre_mean']:.2f} +- {a['rre_std']:.2f} deg, "
          f"accuracy (RTE<2 m, RRE<5 deg) {a['accuracy']:.1%}")


def _compare(args: argparse.Namespace) -> dict:
    from corri2p import jsonio
    from corri2p.eval.compare import compare_rows, format_comparison
    from corri2p.safewrite import atomic_text

    if args.leaderboard is None:
        raise Corri2pError("--compare needs --leaderboard DIR (the folder holding both rows)")
    a, b = args.compare
    result = compare_rows(args.leaderboard, a, b)
    print(format_comparison(a, b, result))
    doc = {"a": a, "b": b, "leaderboard": str(args.leaderboard),
           **{flag: c.as_dict() for flag, c in result.items()}}
    if args.json:
        atomic_text(args.json, jsonio.dumps(doc, indent=2))
    return doc


def _verify_data(test_file: Path, trust_unverified: bool) -> None:
    """The prepared folder of ``test_file`` verified against its manifest (the prep's
    checksums; a changed byte is refused), or refused without one unless trusted."""
    import json

    from corri2p.data.engine import verify_outputs

    manifest = test_file.parent / "manifest.json"
    if not manifest.is_file():
        if trust_unverified:
            return
        raise InputError(test_file, "its folder has no manifest.json to verify it by (not made "
                                    "by prep/kitti.py or prep/nuscenes.py, or damaged); pass "
                                    "--trust-unverified to score against it anyway")
    try:
        recorded = json.loads(manifest.read_text())
    except (OSError, ValueError) as e:
        raise InputError(manifest, f"not readable ({e})") from None
    if test_file.name not in recorded.get("checksums", {}):
        if trust_unverified:
            return
        raise InputError(test_file, f"not listed in {manifest}; pass --trust-unverified to "
                                    "score against it anyway")
    verify_outputs(test_file.parent, recorded, full=True, only=[test_file.name])


@cli_errors
def main(argv: list[str] | None = None) -> dict:
    from corri2p import jsonio
    from corri2p.safewrite import atomic_text

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--predictions", type=Path)
    p.add_argument("--data", type=Path,
                   help="prepared folder (holding test.h5) or a test pair file")
    p.add_argument("--compare", nargs=2, metavar=("A", "B"),
                   help="compare two rows of --leaderboard on their common pairs")
    p.add_argument("--leaderboard", type=Path, help="with --compare: the leaderboard folder")
    p.add_argument("--json", type=Path, help="with --compare: also write the result as JSON")
    p.add_argument("--out", type=Path, help="where to write summary.json and per_pair.csv")
    p.add_argument("--submit", type=Path, help="a leaderboard folder to add the row to")
    p.add_argument("--name", help="the row's name in the tables (with --submit)")
    p.add_argument("--overwrite", action="store_true", help="replace a submission of that name")
    p.add_argument("--trust-unverified", action="store_true",
                   help="score against a test file that has no prep manifest to verify it by")
    args = p.parse_args(argv)
    if args.compare:
        return _compare(args)
    if args.predictions is None or args.data is None:
        raise Corri2pError("--predictions and --data are required (or --compare A B "
                           "--leaderboard DIR)")
    test_file = args.data / "test.h5" if args.data.is_dir() else args.data
    if not test_file.exists():
        raise InputError(test_file, "no test pair file (run the prep step first)")
    _verify_data(test_file, args.trust_unverified)
    if not args.predictions.is_file():
        raise InputError(args.predictions, "no such predictions file")
    if args.submit:
        if not args.name:
            raise Corri2pError("--submit needs --name (the row's name in the tables)")
        from corri2p.eval.results import submit
        from corri2p.locks import folder_lock
        from corri2p.methods import load_methods
        from corri2p.report import write_leaderboards

        # the row and the tables as one update: a concurrent submission waits for both
        with folder_lock(args.submit, "adding a submission"):
            entry = submit(args.submit, args.predictions, test_file, args.name, args.overwrite,
                           reserved=tuple(load_methods()))
            write_leaderboards(args.submit)
        _print_summary(args.predictions, entry.scores.summary)
        print(f"submitted {entry.name!r} to {args.submit} (tables: {', '.join(entry.groups)})")
        return entry.scores.summary
    from corri2p.eval.score import score_file

    scores = score_file(args.predictions, test_file)
    out = args.out or args.predictions.parent
    out.mkdir(parents=True, exist_ok=True)
    atomic_text(out / "summary.json", jsonio.dumps(scores.summary, indent=2))
    atomic_text(out / "per_pair.csv", scores.per_pair.to_csv(index=False))
    _print_summary(args.predictions, scores.summary)
    print(f"wrote {out / 'summary.json'} and {out / 'per_pair.csv'}")
    return scores.summary


if __name__ == "__main__":
    from corri2p.isa import exec_with_isa

    exec_with_isa()  # CORRI2P_ISA=avx2: again, on fixed code paths (docs/REPRODUCIBILITY.md)
    main()
