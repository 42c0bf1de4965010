"""Errors that the command-line tools report as one clear line instead of a traceback."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TypeVar

__all__ = ["Corri2pError", "ConfigError", "InputError", "cli_errors", "did_you_mean"]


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
    """Decorate a CLI ``main``: a :class:`Corri2pError` prints ``error: ...`` and exits 2;
    Ctrl-C exits 130 with a one-line message."""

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
        except KeyboardInterrupt:
            print("interrupted: partial work is kept; rerun the same command to resume",
                  file=sys.stderr)
            sys.exit(130)

    return wrapper  # type: ignore[return-value]
