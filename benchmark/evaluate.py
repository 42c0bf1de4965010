#!/usr/bin/env python
"""Score a predictions file (any method, see docs/FORMAT.md) against the frozen test pairs.

    python benchmark/evaluate.py --predictions FILE --data OUT [--out DIR]

Writes DIR/summary.json and DIR/per_pair.csv (DIR defaults to the predictions file's folder)
and prints the headline numbers of both averaging schemes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from corri2p.errors import InputError, cli_errors  # noqa: E402


@cli_errors
def main(argv: list[str] | None = None) -> dict:
    from corri2p import jsonio
    from corri2p.eval.score import score_file

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--predictions", required=True, type=Path)
    p.add_argument("--data", required=True, type=Path,
                   help="prepared folder (holding test.h5) or a test pair file")
    p.add_argument("--out", type=Path, help="where to write summary.json and per_pair.csv")
    args = p.parse_args(argv)
    test_file = args.data / "test.h5" if args.data.is_dir() else args.data
    if not test_file.exists():
        raise InputError(test_file, "no test pair file (run the prep step first)")
    scores = score_file(args.predictions, test_file)
    out = args.out or args.predictions.parent
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(jsonio.dumps(scores.summary, indent=2))
    scores.per_pair.to_csv(out / "per_pair.csv", index=False)
    s, a = scores.summary["paper"], scores.summary["all_pairs"]
    print(f"{args.predictions}: {scores.summary['n_pairs']} test pairs, "
          f"{scores.summary['n_missing']} missing or failed")
    print(f"  successful pairs (RTE<5 m, RRE<10 deg, {s['success_rate']:.1%}): "
          f"RTE {s['rte_mean']:.2f} +- {s['rte_std']:.2f} m, "
          f"RRE {s['rre_mean']:.2f} +- {s['rre_std']:.2f} deg")
    print(f"  all pairs: RTE {a['rte_mean']:.2f} +- {a['rte_std']:.2f} m, "
          f"RRE {a['rre_mean']:.2f} +- {a['rre_std']:.2f} deg, "
          f"accuracy (RTE<2 m, RRE<5 deg) {a['accuracy']:.1%}")
    print(f"wrote {out / 'summary.json'} and {out / 'per_pair.csv'}")
    return scores.summary


if __name__ == "__main__":
    main()
