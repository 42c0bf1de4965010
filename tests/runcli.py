"""Helpers of the tests that run the suite's CLIs as a contributor would (test_extend,
test_first_hour): the docs' code blocks, a CLI run in this process."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TINY = ["epochs=1", "max_steps_per_epoch=1", "batch_size=2", "val.every_epochs=1",
        "val.max_pairs=2"]


def doc_files(doc: Path) -> dict[str, str]:
    """The fenced code blocks of a doc that name a file (```lang file=PATH), by path."""
    text = doc.read_text()
    return {m.group(1): m.group(2) for m in re.finditer(
        r"^```\w+ file=(\S+)\n(.*?)^```", text, flags=re.S | re.M)}


def run_cli(script: str, *args: str) -> subprocess.CompletedProcess:
    """``python benchmark/<script> args`` in this process (as its CLI: exit code, stdout and
    stderr captured)."""
    import contextlib
    import importlib
    import io

    sys.path.insert(0, str(REPO / "benchmark"))
    try:
        module = importlib.import_module(Path(script).stem)
    finally:
        sys.path.pop(0)
    out, err, code = io.StringIO(), io.StringIO(), 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            module.main(list(args))
        except SystemExit as e:
            code = int(e.code or 0)
    return subprocess.CompletedProcess(script, code, out.getvalue(), err.getvalue())
