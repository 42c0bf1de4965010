#!/usr/bin/env python
"""The network zoo (zoo/, docs/ZOO.md): trained networks `make bench` uses instead of training.

    python benchmark/zoo.py build [--dataset NAME ...] [--jobs N] [--dry-run] [key=value ...]
    python benchmark/zoo.py check [--dataset NAME ...] [--probe]
    python benchmark/zoo.py list
    python benchmark/zoo.py migrate
    python benchmark/zoo.py reprobe [--dataset NAME ...]

`build` (`make zoo`) trains every network of zoo/zoo.yaml's bench presets that the zoo lacks,
at the zoo's budget, and exports it as an entry; it is resumable (an interrupted run resumes
from its last epoch, a finished one is only exported, an entry that applies is skipped).
`check` compares every entry with the code here: its network version, its model.pt against its
sha256, and its recorded behaviour (probes recomputed where the code changed, or always with
--probe; docs/ZOO.md), and exits 1 when one is stale. `migrate` records the probes of entries
of the earlier format (valid by their code's bytes) without retraining. `reprobe` records again
the probes of the entries this code trained, on the probes' fixed code paths (for entries
probed on a machine's own code paths before those were fixed). key=value overrides go
to the bench presets (e.g. jobs=1, workers=2).
"""

from __future__ import annotations

import argparse
import sys

from corri2p.errors import cli_errors


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("command", choices=["build", "check", "list", "migrate", "reprobe"])
    p.add_argument("--dataset", action="append", default=[], help="a dataset of zoo/zoo.yaml")
    p.add_argument("--zoo", default="", help="the zoo folder (default: zoo/)")
    p.add_argument("--jobs", type=int, default=2, help="networks trained at once")
    p.add_argument("--dry-run", action="store_true", help="build: say what it would do")
    p.add_argument("--probes", default="",
                   help="migrate: a JSON file of each entry's probes computed on the commit "
                        "that trained it (entry folder name -> probes)")
    p.add_argument("--record", action="store_true",
                   help="check: record the code's source digest in the entries its probes "
                        "reproduce (after a refactor, so that runs need not probe them)")
    p.add_argument("--probe", action="store_true",
                   help="check: recompute every entry's probes, also where the code is unchanged")
    p.add_argument("overrides", nargs="*", help="key=value for the bench presets")
    return p


@cli_errors
def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    from corri2p.bench.zoo_build import build_zoo, check_zoo, migrate_zoo, reprobe_zoo

    if args.command == "build":
        for line in build_zoo(args.zoo, args.dataset, args.jobs, args.overrides, args.dry_run):
            print(line)
        return 0
    if args.command == "migrate":
        import json
        from pathlib import Path

        recorded = json.loads(Path(args.probes).read_text()) if args.probes else None
        print("\n".join(migrate_zoo(args.zoo, args.overrides, recorded)))
        return 0
    if args.command == "reprobe":
        print("\n".join(reprobe_zoo(args.zoo, args.dataset)) or "the zoo has no entries")
        return 0
    check = args.command == "check"
    lines, ok = check_zoo(args.zoo, args.dataset, probe=args.probe and check,
                          record=args.record and check, list_only=not check)
    print("\n".join(lines) if lines else "the zoo has no entries")
    return 0 if ok or args.command == "list" else 1


if __name__ == "__main__":
    from corri2p.isa import exec_with_isa

    exec_with_isa()  # CORRI2P_ISA=avx2: again, on fixed code paths (docs/REPRODUCIBILITY.md)
    sys.exit(main())
