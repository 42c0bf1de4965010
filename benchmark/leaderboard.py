#!/usr/bin/env python
"""Look after a leaderboard folder: list its rows, rebuild its tables, figures and page, or
remove rows.

    python benchmark/leaderboard.py list DIR
    python benchmark/leaderboard.py page DIR
    python benchmark/leaderboard.py remove DIR NAME [NAME ...]

`page` writes every table and figure of DIR from its scored results (results.json) and its
page: DIR/index.html for a folder of your own, leaderboards/index.html (and the README's
results block) for a folder of the suite's leaderboards/. A run of benchmark/run.py adds to a
folder and never removes a row of another method; `remove` is how a row (a method's or a
submission's) leaves it, with its per-pair CSV; the tables and page are rewritten after it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from corri2p.errors import Corri2pError, cli_errors


@cli_errors
def main(argv: list[str] | None = None) -> list[str]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("action", choices=("list", "page", "remove"))
    p.add_argument("folder", type=Path, help="a leaderboard folder (holding results.json)")
    p.add_argument("names", nargs="*", help="with remove: the rows to remove (their names)")
    args = p.parse_args(argv)
    from corri2p.eval.results import load_entries, remove_entries
    from corri2p.report import write_leaderboards

    if not (args.folder / "results.json").is_file():
        raise Corri2pError(f"{args.folder}: no results.json (not a leaderboard folder of this "
                           "version: benchmark/run.py or evaluate.py --submit writes one)")
    if args.action == "list":
        rows = [f"{e.name}\t{e.source}\t{e.label}" for e in load_entries(args.folder)]
        print("\n".join(["name\tsource\tlabel", *rows]))
        return [r.split("\t")[0] for r in rows]
    if args.action == "remove":
        if not args.names:
            raise Corri2pError("remove: name the rows to remove (benchmark/leaderboard.py list "
                               f"{args.folder} lists them)")
        from corri2p.locks import folder_lock

        with folder_lock(args.folder, "removing rows"):  # the rows and tables as one update
            removed = remove_entries(args.folder, args.names)
            write_leaderboards(args.folder)
        print(f"removed {', '.join(removed)} from {args.folder}; tables and page rewritten")
        return removed
    written = write_leaderboards(args.folder)
    page = next((w for w in written if w.name == "index.html"), None)
    print(f"wrote {len(written)} files in {args.folder}"
          + (f"; page {page}" if page else ""))
    return [str(w) for w in written]


if __name__ == "__main__":
    main()
