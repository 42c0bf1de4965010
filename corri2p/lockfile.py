"""The exact package lock, ``requirements.lock``: every Python package ``make`` installs, pinned.

``make`` installs with ``pip install -c requirements.lock``, so an install a month from now
resolves the versions this file names. The file starts with a line
``# inputs: <sha256>``, the hash of the dependency lists of ``pyproject.toml`` it was resolved
from; :func:`check` (``python -m corri2p.lockfile check``, and ``tests/test_lock.py``) fails
when ``pyproject.toml`` changed since (the lock is stale) or when an installed version differs
from the lock. ``make lock`` regenerates it in a fresh virtual environment
(``python -m corri2p.lockfile write`` there); see ``docs/REPRODUCIBILITY.md``.
"""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

try:
    import tomllib
except ImportError:  # Python 3.10
    from pip._vendor import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["inputs_hash", "read_lock", "write", "check"]

ROOT = Path(__file__).resolve().parent.parent
LOCK = "requirements.lock"
EXTRAS = ("dev", "fast")
_PIN = re.compile(r"^([A-Za-z0-9_.\-]+)==(\S+)$")


def inputs_hash(pyproject: str | Path = ROOT / "pyproject.toml") -> str:
    """sha256 of the dependencies and the extras ``make`` installs, as parsed from the file
    (formatting and comments do not count)."""
    project = tomllib.loads(Path(pyproject).read_text())["project"]
    deps = {"dependencies": sorted(project.get("dependencies", [])),
            "extras": {e: sorted(project.get("optional-dependencies", {}).get(e, []))
                       for e in EXTRAS},
            "requires-python": project.get("requires-python")}
    return hashlib.sha256(json.dumps(deps, sort_keys=True).encode()).hexdigest()


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: str | Path = ROOT / LOCK) -> tuple[str | None, dict[str, str]]:
    """``(inputs hash, {canonical name: version})`` of a lock file."""
    pins = {}
    for line in Path(path).read_text().splitlines():
        if (m := _PIN.match(line.strip())):
            pins[_canonical(m.group(1))] = m.group(2)
    return _header(Path(path), "inputs"), pins


def write(path: str | Path = ROOT / LOCK) -> Path:
    """Freeze this environment (pip and setuptools included, the editable corri2p not) into
    the lock file."""
    frozen = subprocess.run([sys.executable, "-m", "pip", "freeze", "--all", "--exclude-editable"],
                            check=True, capture_output=True, text=True).stdout
    pins = sorted((ln for ln in frozen.splitlines() if _PIN.match(ln)), key=str.lower)
    header = ["# Exact versions of every Python package `make` installs (pip install -c).",
              "# Regenerate with `make lock` after changing pyproject.toml's dependencies.",
              f"# python: {sys.version.split()[0]} on {sys.platform}",
              f"# inputs: {inputs_hash()}"]
    path = Path(path)
    path.write_text("\n".join(header + pins) + "\n")
    return path


def check(path: str | Path = ROOT / LOCK) -> list[str]:
    """Problems of the lock against ``pyproject.toml`` and this environment (empty if none)."""
    path = Path(path)
    if not path.is_file():
        return [f"{path}: missing; run `make lock`"]
    inputs, pins = read_lock(path)
    problems = []
    if inputs != inputs_hash():
        problems.append(f"{path}: stale: pyproject.toml's dependencies changed since it was "
                        "written; run `make lock`")
    locked_python = _header(path, "python")
    here = f"{sys.version_info.major}.{sys.version_info.minor}"
    if locked_python and ".".join(locked_python.split()[0].split(".")[:2]) != here:
        problems.append(f"{path}: resolved for Python {locked_python}, this is Python {here}; "
                        "run `make lock` with this Python")
    for name, version in sorted(pins.items()):
        try:  # the copy `import` finds (not a vendored copy elsewhere on sys.path)
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            problems.append(f"{name}=={version} is locked but not installed")
            continue
        if have != version:  # exactly, local labels too (torch +cpu against +cu130)
            problems.append(f"{name}: {have} installed, {version} locked")
    return problems


def _header(path: Path, key: str) -> str | None:
    for line in path.read_text().splitlines():
        if line.startswith(f"# {key}:"):
            return line.split(":", 1)[1].strip()
    return None


if __name__ == "__main__":
    if sys.argv[1:] == ["write"]:
        print(write())
    elif sys.argv[1:] == ["check"]:
        found = check()
        print("\n".join(found) or f"{LOCK}: up to date and installed")
        sys.exit(1 if found else 0)
    else:
        sys.exit("usage: python -m corri2p.lockfile write|check")
