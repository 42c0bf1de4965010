"""One writer at a time: a lock file per folder the suite writes.

Every folder the suite writes (a prepared folder, a bench output root with its network and
prediction caches, a leaderboard folder, the leaderboards root, a zoo dataset) is written
under :func:`folder_lock`: an exclusive ``fcntl.flock`` on ``<folder>/.corri2p.lock`` through
the `filelock <https://py-filelock.readthedocs.io>`_ library's ``FileLock`` (the kernel
releases it when the holder dies, even by ``kill -9``, so a lock is never left stale). A
second process that wants the folder waits, saying once in one line which folder it waits for,
and then finds what the first one wrote (a finished prep, a cached network, the other
submission's row) instead of writing beside it.

Locks are re-entrant within a process (a harness run holding its leaderboard folder may call
the reporting layer, which takes it again) and are always taken in the same order, outer
folder first: bench output root, prepared folder, leaderboard folder, leaderboards root.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import Corri2pError
from .logs import get_logger

__all__ = ["LOCK_FILE", "folder_lock", "held", "try_lock", "writable"]

LOCK_FILE = ".corri2p.lock"

log = get_logger(__name__)

# resolved lock path -> (FileLock, depth) of the locks this process holds
_held: dict[str, list] = {}


def held(folder: str | Path, name: str = LOCK_FILE) -> bool:
    """Whether this process holds the lock ``name`` of ``folder``."""
    return str((Path(folder) / name).resolve()) in _held


def _lock_of(path: Path):
    from filelock import FileLock

    # thread_local=False: a lock taken by the main thread is held for the whole process
    return FileLock(path, thread_local=False)


def _cannot(folder: Path, e: OSError) -> Corri2pError:
    return Corri2pError(f"{folder}: cannot write the folder ({e.strerror or e})")


@contextmanager
def folder_lock(folder: str | Path, what: str, *, wait: bool = True,
                name: str = LOCK_FILE) -> Iterator[Path]:
    """Hold the lock ``name`` of ``folder`` (made if absent) for the ``with`` block.

    Another process holding it: wait for it (``wait``, logging one line naming the folder and
    ``what`` this process wants to do), or raise :class:`Corri2pError` in one line. A folder
    that cannot be written (read-only, permission) raises :class:`Corri2pError` naming it.
    Yields the folder."""
    from filelock import Timeout

    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _cannot(folder, e) from None
    path = (folder / name).resolve()
    key = str(path)
    if key in _held:
        _held[key][1] += 1
        try:
            yield folder
        finally:
            _held[key][1] -= 1
        return
    lock = _lock_of(path)
    try:
        try:
            lock.acquire(timeout=0)
        except Timeout:
            if not wait:
                raise Corri2pError(f"{folder}: another process is writing it ({path.name} is "
                                   f"held); {what} refused: try again when it has finished"
                                   ) from None
            log.warning("%s: another process is writing it; waiting for it to finish before "
                        "%s", folder, what)
            lock.acquire()
    except OSError as e:
        if e.errno in (errno.EACCES, errno.EROFS, errno.EPERM, errno.ENOSPC, errno.EDQUOT):
            raise _cannot(folder, e) from None
        raise
    _held[key] = [lock, 1]
    try:
        yield folder
    finally:
        del _held[key]
        lock.release()


def try_lock(folder: str | Path, name: str):
    """Take the lock ``name`` of ``folder`` now if it is free: the ``FileLock`` (release it
    with ``.release()``), or None when another process holds it."""
    from filelock import Timeout

    path = (Path(folder) / name).resolve()
    lock = _lock_of(path)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        return None
    return lock


def writable(folder: str | Path) -> bool:
    """Whether ``folder`` (or, when it does not exist yet, its nearest existing parent) can be
    written: a read-only finished folder is read without a lock."""
    p = Path(folder)
    while not p.exists() and p != p.parent:
        p = p.parent
    return os.access(p, os.W_OK | os.X_OK)
