"""What every console script shares: error reporting and exit codes.

``run_cli(prog, main_fn)`` runs a command's body so that

* :class:`~hl.errors.InputError` prints ``prog: error: message`` (one line) and exits 2;
* a command-line mistake that argparse catches is reported the same way
  (one line naming the problem, exit 2), not as a usage screen;
* Ctrl-C or SIGTERM outside an optimisation exits 130 quietly (inside one,
  the loop stops after the current iteration and saves a checkpoint first);
* anything else (a bug) propagates with its traceback (exit 1);
* warnings from validation print as ``prog: warning: ...`` lines.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
import threading
from typing import Callable, Iterator, Sequence

from .errors import InputError

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130


class _OneLine(logging.Formatter):
    def __init__(self, prog: str):
        super().__init__()
        self.prog = prog

    def format(self, record):
        return f"{self.prog}: {record.levelname.lower()}: {record.getMessage()}"


def setup_logging(prog: str, verbose: bool = False) -> None:
    """Route the ``hl`` logger (and edits/segmentation) to stderr as one-line messages."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_OneLine(prog))
    for name in ("hl", "edits", "segmentation"):
        logger = logging.getLogger(name)
        logger.handlers[:] = [handler]
        logger.setLevel(logging.DEBUG if verbose else logging.INFO)
        logger.propagate = False


class ArgumentParser(argparse.ArgumentParser):
    """argparse that reports mistakes as :class:`InputError` (one line, exit 2)."""

    def error(self, message):
        raise InputError(f"{message} (see {self.prog} --help)")


def add_version_option(parser: argparse.ArgumentParser) -> None:
    """``--version``: print ``PROG VERSION`` (the installed hl's) and exit 0."""
    from . import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}",
                        help="print the version and exit")


def _argparse_error(self, message):
    raise InputError(f"{message} (see {self.prog} --help)")


@contextlib.contextmanager
def _one_line_argparse_errors() -> Iterator[None]:
    """While a command runs, every argparse parser reports errors as InputError.

    Commands that build a plain ``argparse.ArgumentParser`` (or a subclass
    that does not override ``error``) so follow the one-line convention too.
    """
    previous = argparse.ArgumentParser.error
    argparse.ArgumentParser.error = _argparse_error
    try:
        yield
    finally:
        argparse.ArgumentParser.error = previous


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM behaves like Ctrl-C: ``finally`` blocks run, temporary files are removed, exit 130."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_cli(prog: str, body: Callable[[Sequence[str] | None], int | None],
            argv: Sequence[str] | None = None) -> int:
    """Run ``body(argv)`` with the project's error conventions; return the exit code."""
    setup_logging(prog)
    try:
        with _sigterm_as_interrupt(), _one_line_argparse_errors():
            code = body(argv)
    except InputError as exc:
        message = " ".join(str(exc).split())  # always one line
        print(f"{prog}: error: {message}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return int(code or 0)
