"""Errors that the command-line tools report as one clear line instead of a traceback."""

from __future__ import annotations

import errno
import functools
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TypeVar

__all__ = ["Corri2pError", "ConfigError", "InputError", "WriteError", "cli_errors", "did_you_mean",
           "WRITE_ERRNOS"]


class Corri2pError(Exception):
    """Base class of every error the suite reports to the user as one line."""


class ConfigError(Corri2pError):
    """A bad configuration (an unknown key, a value of the wrong type): ``detail`` says what,
    without the ``bad configuration:`` of the message, for callers that name the section.

    >>> e = ConfigError("net.corri2p.lr: not a number"); str(e), e.detail
    ('bad configuration: net.corri2p.lr: not a number', 'net.corri2p.lr: not a number')
    """

    def __init__(self, detail: str):
        self.detail = detail
        super().__init__(f"bad configuration: {detail}")

    def __reduce__(self):
        return (type(self), (self.detail,))


class InputError(Corri2pError):
    """A bad input file: the message names the file and the problem.

    >>> str(InputError("seq/00/velodyne/000001.bin", "truncated: 10 bytes, not a multiple of 16"))
    'seq/00/velodyne/000001.bin: truncated: 10 bytes, not a multiple of 16'
    """

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self):  # picklable, so it crosses process pools intact
        return (type(self), (self.path, self.problem))


class WriteError(Corri2pError):
    """A file that could not be written (disk full, file-size limit, read-only): the message
    names the file and the cause; nothing half-written is left under the file's name.

    >>> str(WriteError("out/test.h5", "No space left on device"))
    'out/test.h5: cannot write (No space left on device)'
    """

    def __init__(self, path: str | Path, cause: str):
        self.path = str(path)
        self.cause = cause
        super().__init__(f"{self.path}: cannot write ({cause})")

    def __reduce__(self):  # picklable, so it crosses process pools intact
        return (type(self), (self.path, self.cause))


# the errnos of a write that the machine refused (not a bug): disk full, quota, file too large,
# read-only file system, permission, I/O error
WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM,
                errno.EIO}


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """`` (did you mean 'a' or 'b'?)`` for the ``choices`` close to ``word`` ("" for none).

    >>> did_you_mean("tabel1", ["table1", "table2", "all"])
    " (did you mean 'table1' or 'table2'?)"
    """
    import difflib

    close = difflib.get_close_matches(word, list(choices), n=2, cutoff=0.6)
    return f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""


F = TypeVar("F", bound=Callable[..., object])


def cli_errors(main: F) -> F:
    """Decorate a CLI ``main``: a :class:`Corri2pError` (and an ``OSError`` of a refused write,
    :data:`WRITE_ERRNOS`) prints ``error: ...`` and exits 2; Ctrl-C exits 130 with a one-line
    message."""

    @functools.wraps(main)
    def wrapper(*args, **kwargs):
        try:
            return main(*args, **kwargs)
        except Corri2pError as e:
            print(f"error: {e}", file=sys.stderr)
            sys.exit(2)
        except BrokenPipeError:  # the reader stopped early (``| head``): not an error
            sys.stderr.close()
            sys.exit(0)
        except OSError as e:  # the machine refused a write: one line naming the file
            if e.errno not in WRITE_ERRNOS:
                raise
            where = f"{e.filename}: " if e.filename else ""
            print(f"error: {where}cannot write ({e.strerror or e})", file=sys.stderr)
            sys.exit(2)
        except KeyboardInterrupt:
            print("interrupted: partial work is kept; rerun the same command to resume",
                  file=sys.stderr)
            sys.exit(130)

    return wrapper  # type: ignore[return-value]
