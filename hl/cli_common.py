"""What every console script shares: error reporting and exit codes.

``run_cli(prog, main_fn)`` runs a command's body so that

* :class:`~hl.errors.InputError` prints ``prog: error: message`` (one line) and exits 2;
* Ctrl-C outside an optimisation exits 130 quietly;
* anything else (a bug) propagates with its traceback (exit 1);
* warnings from validation print as ``prog: warning: ...`` lines.
"""

from __future__ import annotations

import logging
import sys
from typing import Callable, Sequence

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


def run_cli(prog: str, body: Callable[[Sequence[str] | None], int | None],
            argv: Sequence[str] | None = None) -> int:
    """Run ``body(argv)`` with the project's error conventions; return the exit code."""
    setup_logging(prog)
    try:
        code = body(argv)
    except InputError as exc:
        message = " ".join(str(exc).split())  # always one line
        print(f"{prog}: error: {message}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return int(code or 0)
