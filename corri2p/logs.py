"""The suite's logging: one logger per module (``log = get_logger(__name__)``), whose records
go to standard error as plain lines (``warning: ...`` / ``error: ...`` for those levels), so
that progress stays readable when the output is a file or a pipe (one line per finished
stage; the tqdm bars only draw on a terminal).

The ``corri2p`` logger gets its handler on the first :func:`get_logger` call, not at import.
The handler looks up ``sys.stderr`` when it writes, so a redirection (or pytest's capture)
set up after that call still sees every line. A program that embeds the suite may configure
the ``corri2p`` logger itself: :func:`get_logger` then adds nothing (``propagate`` off and any
handler of its own).
"""

from __future__ import annotations

import logging
import sys

__all__ = ["get_logger", "set_verbosity"]

ROOT = "corri2p"


class _Stderr(logging.Handler):
    """Write each record to the ``sys.stderr`` of the moment it is written."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            sys.stderr.write(self.format(record) + "\n")
            sys.stderr.flush()
        except Exception:  # noqa: BLE001 (logging's own contract: never raise from emit)
            self.handleError(record)


class _Plain(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        if record.exc_info:
            msg += "\n" + self.formatException(record.exc_info)
        if record.levelno >= logging.ERROR:
            return f"error: {msg}"
        if record.levelno >= logging.WARNING:
            return f"warning: {msg}"
        return msg


def _configure() -> None:
    root = logging.getLogger(ROOT)
    if root.handlers:
        return
    handler = _Stderr()
    handler.setFormatter(_Plain())
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    root.propagate = False


def get_logger(name: str) -> logging.Logger:
    """The logger of module ``name`` (``corri2p.*``; a CLI's own ``__name__`` is put under
    ``corri2p.cli``)."""
    _configure()
    if name != ROOT and not name.startswith(ROOT + "."):
        name = f"{ROOT}.cli.{name.rsplit('.', 1)[-1]}"
    return logging.getLogger(name)


def set_verbosity(quiet: bool = False, verbose: bool = False) -> None:
    """``--quiet``: warnings and errors only; ``--verbose``: debug records too."""
    _configure()
    logging.getLogger(ROOT).setLevel(
        logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO)
