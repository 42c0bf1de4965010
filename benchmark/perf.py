#!/usr/bin/env python
"""Speed and memory benchmarks; each writes its table to leaderboards/perf/.

    python benchmark/perf.py prep      [options]   # prep frames/s per worker, 1 -> 2 workers
    python benchmark/perf.py solvers   [options]   # pose solvers: time and success
    python benchmark/perf.py model     [options]   # network size, FLOPs, inference, training
    python benchmark/perf.py curve     [options]   # CorrI2P registration vs training steps
    python benchmark/perf.py protocol  [options]   # cell corners (official) vs centres: pose bias
    python benchmark/perf.py resources [options]   # a training step's memory and time, data sizes
"""

from __future__ import annotations

import importlib
import sys

from corri2p.errors import cli_errors

# command -> the library module (corri2p/bench/perf_<command>.py) whose main() it runs
COMMANDS = {name: f"corri2p.bench.perf_{name}"
            for name in ("prep", "solvers", "model", "curve", "protocol", "resources")}


@cli_errors
def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in COMMANDS:
        print(__doc__.strip(), file=sys.stderr)
        sys.exit(0 if argv and argv[0] in ("-h", "--help") else 2)
    module = importlib.import_module(COMMANDS[argv[0]])
    module.main(argv[1:])


if __name__ == "__main__":
    main()
