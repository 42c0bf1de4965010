"""Where things live. One fixed layout, relative to the working directory unless overridden by
the environment variable ``CORRI2P_HOME``. Nothing here creates folders."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["home", "data_dir", "raw_dir", "prepared_dir", "outputs_dir", "leaderboards_dir"]


def home() -> Path:
    """The suite's root folder (default: the current working directory)."""
    return Path(os.environ.get("CORRI2P_HOME", ".")).resolve()


def data_dir() -> Path:
    return home() / "data"


def raw_dir(dataset: str) -> Path:
    """Raw data of a dataset, e.g. ``data/raw/synth-kitti``."""
    return data_dir() / "raw" / dataset


def prepared_dir(name: str) -> Path:
    """Prepared pair files of a preset, e.g. ``data/prepared/kitti-cpu-n4096-160x512-s0``."""
    return data_dir() / "prepared" / name


def outputs_dir() -> Path:
    """Checkpoints, predictions and per-run configs."""
    return home() / "outputs"


def cwd_relative(path: str | Path) -> str:
    """``path`` relative to the working directory when below it (for committed outputs), else
    as given."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def leaderboards_dir() -> Path:
    return home() / "leaderboards"
