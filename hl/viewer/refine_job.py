"""The viewer's "Refine" button: ``hl.refine`` in a background thread, into a new run directory.

The clicks marked on the page (vertex ids "in" and "out") go to :func:`hl.refine.refine`, which
continues the optimisation from the run's field with a constraint on them and writes an ordinary
run directory. The source run is never written to; the new one is ``<run>-refined-<k>`` beside it
(:func:`hl.refine.refined_run_dir`: the first ``k`` not taken), so nothing is ever overwritten.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Callable

from ..errors import InputError

log = logging.getLogger("hl")


class RefineJob:
    """One refinement running in its own thread.

    Parameters
    ----------
    run_dir : path of the source run
    include, exclude : lists of vertex ids
    iterations : int
        Guided iterations (after hl.refine's click-only ones).
    on_progress : callable (done, total)
    on_done : callable (new run directory)
    on_error : callable (message, is_input_error)
        ``is_input_error`` False means a bug (its traceback is logged).
    out_dir : path, optional
        Default: ``<run>-refined-<k>`` beside the source.
    """

    def __init__(self, run_dir, include, exclude, iterations: int, on_progress: Callable[[int, int], None],
                 on_done: Callable[[Path], None], on_error: Callable[[str, bool], None], out_dir=None):
        self.run_dir = Path(run_dir)
        self.include, self.exclude = [int(v) for v in include], [int(v) for v in exclude]
        self.iterations = int(iterations)
        if out_dir is None:
            from ..refine import refined_run_dir

            out_dir = refined_run_dir(self.run_dir.resolve())
        self.out_dir = Path(out_dir)
        self.on_progress, self.on_done, self.on_error = on_progress, on_done, on_error
        self.thread = threading.Thread(target=self._run, name="hl-view-refine", daemon=True)
        self.finished = threading.Event()  # set before on_done / on_error run, so they see it finished

    def start(self) -> "RefineJob":
        self.thread.start()
        return self

    @property
    def running(self) -> bool:
        return self.thread.is_alive() and not self.finished.is_set()

    def _run(self) -> None:
        try:
            from ..refine import refine

            refine(self.run_dir, include=self.include, exclude=self.exclude, iterations=self.iterations,
                   run_dir=self.out_dir, progress=False, callback=self.on_progress)
        except InputError as exc:
            self.finished.set()
            self.on_error(" ".join(str(exc).split()), True)
        except Exception as exc:  # a bug: keep the traceback for the report, tell the page
            log.exception("refinement failed")
            self.finished.set()
            self.on_error(f"{type(exc).__name__}: {exc} (a bug in hl; the traceback is in the terminal)", False)
        else:
            self.finished.set()
            self.on_done(self.out_dir)
