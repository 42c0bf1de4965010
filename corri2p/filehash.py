"""File checksums: sha256 of a file, and a ``<file>.sha256`` record written beside a cached
result when it is made, so that a later run reuses the result only if it is still the same
bytes (a truncated, edited or replaced file is detected); and the content digest of a test set
(:func:`test_set_digest`), which the prep records and the evaluation checks."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

__all__ = ["sha256_file", "record_checksum", "checksum_matches", "test_set_digest"]


def sha256_file(path: str | Path, chunk: int = 1 << 22) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def _record(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def record_checksum(path: str | Path, for_path: str | Path | None = None) -> Path:
    """Write ``<for_path>.sha256`` (atomically) holding the sha256 of ``path``; ``for_path``
    (default ``path``) is the name the file will have, so that a file can be recorded before
    it is renamed into place."""
    path = Path(path)
    rec = _record(Path(for_path) if for_path is not None else path)
    tmp = rec.with_name(rec.name + f".tmp{os.getpid()}")
    tmp.write_text(sha256_file(path) + "\n")
    os.replace(tmp, rec)
    return rec


def checksum_matches(path: str | Path) -> bool | None:
    """True if ``path`` exists and matches its ``.sha256`` record, False if it exists and does
    not (or is missing), None when no record was written."""
    path = Path(path)
    rec = _record(path)
    if not rec.is_file():
        return None
    if not path.is_file():
        return False
    return rec.read_text().strip() == sha256_file(path)


def test_set_digest(pair_ids: Iterable[str], T_cam_pc: np.ndarray,
                    derivation: str | None = None) -> str:
    """The fingerprint of a test set from its content: sha256 (hex) of its pair ids, each
    followed by a newline (UTF-8), then its frozen poses ``T_cam_pc`` (M, 4, 4) as
    little-endian float64 in C order, then, for a derived (corrupted) test set only, the bytes
    ``derivation\n`` and its ``derivation`` attribute (JSON text, UTF-8), which names its
    parent, corruption, severity and seed: a derived set that keeps the poses (an image
    corruption) still has its own fingerprint. One definition for the prep and the derived
    sets, which record it in ``test.h5`` and ``test_poses.csv``, and for
    :func:`corri2p.eval.predictions.test_set_fingerprint`, which reads it from a file."""
    h = hashlib.sha256("".join(f"{i}\n" for i in pair_ids).encode())
    h.update(np.ascontiguousarray(np.asarray(T_cam_pc, dtype="<f8")).tobytes())
    if derivation is not None:
        h.update(b"derivation\n" + derivation.encode())
    return h.hexdigest()
