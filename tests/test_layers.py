"""The layer contract (pyproject.toml [tool.importlinter], docs/ARCHITECTURE.md): the package
keeps it, and the check fails on an upward import or an import cycle."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(root: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` on the package under ``root`` (its pyproject.toml's contracts)."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([str(LINT), "--config", str(root / "pyproject.toml"), "--no-cache"],
                          capture_output=True, text=True, cwd=root, env=env)


def _copy(tmp: Path) -> Path:
    root = tmp / "repo"
    shutil.copytree(REPO / "corri2p", root / "corri2p",
                    ignore=shutil.ignore_patterns("__pycache__", "*.yaml"))
    shutil.copy(REPO / "pyproject.toml", root / "pyproject.toml")
    return root


def test_the_package_keeps_its_layers():
    proc = _lint(REPO)
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert "layers KEPT" in proc.stdout and "no import cycles KEPT" in proc.stdout
    assert "reporting reads scores, never a method's code KEPT" in proc.stdout


def test_an_upward_import_breaks_the_contract(tmp_path):
    root = _copy(tmp_path)
    metrics = root / "corri2p" / "metrics" / "pose.py"
    metrics.write_text(metrics.read_text() + "\n\ndef _late():\n"
                       "    from ..report import write_leaderboards  # upward, even lazily\n"
                       "    return write_leaderboards\n")
    proc = _lint(root)
    assert proc.returncode == 1
    assert "layers BROKEN" in proc.stdout
    assert "corri2p.metrics.pose -> corri2p.report" in proc.stdout


def test_an_import_cycle_breaks_the_contract(tmp_path):
    root = _copy(tmp_path)
    geometry = root / "corri2p" / "geometry.py"
    (root / "corri2p" / "cyclic.py").write_text("from . import geometry  # noqa\n")
    geometry.write_text(geometry.read_text() + "\n\nfrom . import cyclic  # noqa: E402\n")
    proc = _lint(root)
    assert proc.returncode == 1 and "no import cycles BROKEN" in proc.stdout
