"""Reporting, the top layer: the paper's tables, figures and indexes of a leaderboard folder,
written from its scored results (:mod:`corri2p.eval.results`); it never imports a method.

``run_and_report(conf)`` is the whole main job: the harness (``corri2p.bench``), then the
tables of its folder.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from .leaderboards import publish, write_leaderboards, write_root_index
from .rows import method_display
from .tables import TABLES

__all__ = ["TABLES", "write_leaderboards", "write_root_index", "publish", "method_display",
           "run_and_report"]


def run_and_report(conf: DictConfig) -> Path:
    """``run_benchmark(conf)`` (a bench config: ``corri2p.bench.harness.build_bench_conf``),
    then ``write_leaderboards`` of its folder; return the folder."""
    from ..bench.harness import run_benchmark

    if getattr(conf, "robust", None):  # the clean run, then every derived set (ROBUSTNESS.md)
        from ..bench.robust import run_robustness

        out = run_robustness(conf)
    else:
        out = run_benchmark(conf)
    write_leaderboards(out)
    return out
