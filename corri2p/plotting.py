"""Shared figure plumbing for the leaderboards and perf tables (matplotlib, imported lazily)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["finish_figure"]


def finish_figure(fig: Any, axes: Any, title: str, path: Path, legend: bool = False,
                  ylim: tuple[float, float] | None = None, axis_off: bool = False,
                  fig_legend: list[tuple[Any, str]] | None = None) -> Path:
    """Common end of every figure: grid / legend (or no axes), title, layout, PNG, close.
    ``legend``: one in each axes; ``fig_legend``: (handle, label) pairs in one legend for the
    whole figure, to the right of the axes (outside the data)."""
    import matplotlib.pyplot as plt

    for a in np.ravel(axes):
        if axis_off:
            a.axis("off")
            continue
        if ylim is not None:
            a.set_ylim(*ylim)
        a.grid(alpha=0.3)
        if legend:
            a.legend()
    fig.suptitle(title)
    fig.tight_layout()
    if fig_legend:
        handles, labels = zip(*fig_legend)
        fig.legend(handles, labels, loc="center left", bbox_to_anchor=(1.0, 0.5),
                   frameon=False)
    import io

    from .safewrite import atomic_write

    buf = io.BytesIO()  # drawn in memory, then renamed into place: never a torn PNG
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight" if fig_legend else None)
    plt.close(fig)
    data = buf.getvalue()
    atomic_write(path, lambda fh: fh.write(data))
    return path
