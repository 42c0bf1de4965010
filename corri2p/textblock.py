"""A generated block inside a hand-written text file (the README's results and resources
blocks): the text between two marker lines, rewritten in place."""

from __future__ import annotations

from pathlib import Path

__all__ = ["replace_block"]


def replace_block(path: str | Path, begin: str, end: str, block: str) -> bool:
    """Replace the text of ``path`` from the marker ``begin`` to ``end`` (both included) by
    ``block`` (which holds the markers again); nothing when the file lacks a marker. True when
    the file changed."""
    path = Path(path)
    text = path.read_text()
    if begin not in text or end not in text:
        return False
    head, rest = text.split(begin, 1)
    new = head + block + rest.split(end, 1)[1]
    if new != text:
        from .safewrite import atomic_text

        atomic_text(path, new)
    return new != text
