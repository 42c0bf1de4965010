"""Writes that either finish or leave nothing: atomic files and HDF5 files, with write errors
(disk full, file-size limit, read-only) reported as one :class:`~corri2p.errors.WriteError`
naming the file and the cause.

A file is written as ``<name>.partial`` (or ``<name>.tmp<pid>``) and renamed onto its name only
once complete and flushed, so a reader never sees a half-written file under the real name and
a rerun redoes what failed.

HDF5 needs care: the library buffers writes (chunk and metadata caches) and flushes them when
an object is closed, so a refused write surfaces late, often in a destructor where h5py can
only print "Exception ignored", and a file whose flush failed cannot be closed: the HDF5
library keeps it open and crashes at interpreter exit (a segmentation fault). :func:`h5_output`
(and :class:`~corri2p.data.pairs.PairWriter`) make every refused write an exception of the
``with`` block (:func:`h5_unraisable`), and release a broken file by pointing its descriptor
at ``/dev/null`` (the pending writes go nowhere, the library closes it) before deleting it.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .errors import WRITE_ERRNOS, WriteError

__all__ = ["atomic_write", "atomic_text", "h5_output", "h5_unraisable", "write_error",
           "release_h5"]


def write_error(path: str | Path, e: BaseException) -> WriteError | None:
    """The :class:`WriteError` of ``e`` when it is a refused write (an ``OSError`` of
    :data:`~corri2p.errors.WRITE_ERRNOS`, or an HDF5 error whose message carries one), else
    None (a bug: let it propagate)."""
    if isinstance(e, WriteError):
        return e
    code = getattr(e, "errno", None)
    if code is None or code not in WRITE_ERRNOS:
        m = re.search(r"errno = (\d+)", str(e))
        code = int(m.group(1)) if m else None
    if code is None or code not in WRITE_ERRNOS:
        return None
    return WriteError(path, os.strerror(code))


def atomic_write(path: str | Path, write: Callable[[Any], None], suffix: str = "") -> Path:
    """Write ``path`` through ``write(fh)`` (a binary file object) into a temporary file beside
    it, flushed and renamed onto ``path``; a refused write removes the temporary file and
    raises :class:`WriteError` naming ``path``."""
    path = Path(path)
    tmp = path.with_name(path.name + (suffix or f".tmp{os.getpid()}"))
    try:
        with open(tmp, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        err = write_error(path, e)
        if err is None:
            raise
        raise err from None
    return path


def atomic_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write` of ``text`` (UTF-8)."""
    data = text.encode()
    return atomic_write(path, lambda fh: fh.write(data))


@contextmanager
def h5_unraisable(path: str | Path) -> Iterator[None]:
    """Raise, at the end of the block, the first refused write that h5py met in a destructor
    (a dataset closed and flushed when its last reference went: h5py can only print it and
    pass it to ``sys.unraisablehook``, as "Exception ignored"); other errors go to the hooks
    as before. Let every h5py object of the block go inside it."""
    import sys

    met: list[BaseException] = []
    unraisable, excepthook = sys.unraisablehook, sys.excepthook

    def on_unraisable(u: Any) -> None:
        if u.exc_value is not None and write_error(path, u.exc_value) is not None:
            met.append(u.exc_value)
        else:
            unraisable(u)

    def on_print(kind: type, value: BaseException, tb: Any) -> None:
        # Cython prints a destructor's error (PyErr_PrintEx) before it passes it on
        if write_error(path, value) is None:
            excepthook(kind, value, tb)

    sys.unraisablehook, sys.excepthook = on_unraisable, on_print
    try:
        yield
    finally:
        sys.unraisablehook, sys.excepthook = unraisable, excepthook
    if met:
        raise met[0]


def release_h5(h5: Any) -> None:
    """Close an h5py file whose writes fail: its descriptor is pointed at ``/dev/null`` so the
    library's pending writes succeed into nothing and it can let the file go (the caller
    deletes the file)."""
    try:
        fd = h5.id.get_vfd_handle()
        null = os.open(os.devnull, os.O_RDWR)
        try:
            os.dup2(null, fd)
        finally:
            os.close(null)
    except (OSError, ValueError, RuntimeError, TypeError):
        pass  # already closed, or not a POSIX file: close as it is
    try:
        h5.close()
    except (OSError, RuntimeError, ValueError):
        pass


@contextmanager
def h5_output(path: str | Path, partial: bool = True, **kwargs: Any) -> Iterator[Any]:
    """An ``h5py.File`` open for writing ``<path>.partial`` (``partial``; else ``path`` itself,
    for a caller that writes a temporary name of its own), renamed onto ``path`` when the
    block ends; a refused write anywhere in the block (also one met where h5py closes an
    object, :func:`h5_unraisable`) or in the final close removes the file written and raises
    :class:`WriteError` naming it."""
    import h5py

    path = Path(path)
    tmp = path.with_name(path.name + ".partial") if partial else path
    try:
        h5 = h5py.File(tmp, "w", **kwargs)
    except OSError as e:
        err = write_error(path, e)
        if err is None:
            raise
        raise err from None
    try:
        with h5_unraisable(path):
            yield h5
            h5.close()
        if partial:
            os.replace(tmp, path)
    except BaseException as e:
        release_h5(h5)
        tmp.unlink(missing_ok=True)
        err = write_error(tmp if not partial else path, e)
        if err is None or err is e:
            raise
        raise err from None
