"""The optimisation loop that every hl optimisation shares (highlight, refine, stylize).

:func:`optimise` runs ``step()`` until the state reaches its iteration count,
with what a long CPU job needs around it: a progress display, snapshots for
the progress figure, periodic checkpoints, a per-iteration callback, and a
first Ctrl-C / SIGTERM that stops cleanly after the current iteration (a
second one stops at once). On CPU it runs with deterministic kernels, so
the same seed gives the same bits at the same thread count.

What a step does, what a snapshot holds and how a checkpoint is written
belong to the caller (:class:`hl.highlighter.Highlighter`,
:class:`hl.stylize.stylizer.Stylizer`); the loop only orders them.
"""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading
import time
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Callable

import torch

from .checkpoint import TrainingState

log = logging.getLogger("hl")

#: Accepted values of ``progress``: a tqdm bar, machine-readable lines on stderr, or nothing.
PROGRESS_MODES = ("bar", "lines", "none")
#: In ``lines`` mode, at most one line per this many seconds (and always the first and the last).
LINE_INTERVAL = 0.25


class Interrupted(KeyboardInterrupt):
    """Raised after Ctrl-C / SIGTERM once the current iteration finished and state was saved.

    Attributes
    ----------
    result : Highlight or Stylization
        The result so far.
    checkpoint : Path or None
        Where the resumable checkpoint was written (None without a run directory).
    """

    def __init__(self, result, checkpoint: Path | None):
        super().__init__(f"interrupted at iteration {result.iterations_done}")
        self.result, self.checkpoint = result, checkpoint


def progress_mode(progress) -> str:
    """``True``/``False`` (the Python API's switch) or a mode name -> one of :data:`PROGRESS_MODES`."""
    if progress is True:
        return "bar"
    if progress is False or progress is None:
        return "none"
    if progress not in PROGRESS_MODES:
        raise ValueError(f"progress must be a bool or one of {', '.join(PROGRESS_MODES)}, not {progress!r}")
    return progress


class Progress:
    """Reports an optimisation's progress as a bar, as lines for other programs, or not at all.

    A line is ``hl-progress {"done": 12, "total": 500, "loss": -0.31, "similarity": 0.31,
    "elapsed": 4.2, "desc": "highlight"}`` on stderr: what the Blender add-on and other
    front ends parse (one JSON object after a fixed word, so the rest of stderr can be shown as is).

    Parameters
    ----------
    total, initial : int
        Iterations in all, and already done (a resumed run).
    desc : str
        What is running ("highlight", "refine", "stylize").
    mode : bool or str
        See :func:`progress_mode`.
    """

    def __init__(self, total: int, initial: int = 0, desc: str = "highlight", mode="bar"):
        self.mode, self.total, self.done, self.desc = progress_mode(mode), total, initial, desc
        self.start = self.last = time.perf_counter()
        self.bar = None
        if self.mode == "bar":
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=desc, unit="it", dynamic_ncols=True)
        elif self.mode == "lines":
            self._line(None, None, force=True)

    def update(self, loss: float, similarity: float) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(loss=f"{loss:.4f}", refresh=False)
        elif self.mode == "lines":
            self._line(loss, similarity, force=self.done >= self.total)

    def _line(self, loss, similarity, force: bool) -> None:
        now = time.perf_counter()
        if not force and now - self.last < LINE_INTERVAL:
            return
        self.last = now
        record = {"done": self.done, "total": self.total, "loss": loss, "similarity": similarity,
                  "elapsed": round(now - self.start, 3), "desc": self.desc}
        print("hl-progress " + json.dumps(record), file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def optimise(step: Callable[[], tuple[float, float]], state: TrainingState, iterations: int, device: torch.device, *,
             save: Callable[[], object] | None = None, checkpoint_every: int = 0,
             snapshot: Callable[[], torch.Tensor] | None = None, snapshot_every: int = 0, progress="bar",
             desc: str = "highlight", callback: Callable[[int, int], None] | None = None,
             exact_kernels: bool = True) -> TrainingState:
    """Run ``step`` until ``state.iteration == iterations`` or a stop signal; return ``state``.

    Parameters
    ----------
    step : callable() -> (loss, similarity)
        One optimisation iteration.
    state : TrainingState
        Updated in place: iteration count, per-iteration history, snapshots.
    iterations : int
        Where to stop.
    device : torch.device
        On CPU the loop runs with deterministic kernels.
    save : callable(), optional
        Writes a resumable checkpoint of the current state; called every ``checkpoint_every``
        iterations and once at the end (also after a stop).
    snapshot : callable() -> tensor, optional
        Values at all vertices for the progress figure; taken every ``snapshot_every`` iterations
        (0 = about 6 over the run), before that iteration's step.
    progress : bool or str
        See :class:`Progress`.
    desc : str
        Label of the progress display.
    callback : callable(done, total), optional
        Called after every iteration.
    exact_kernels : bool
        Run with deterministic kernels on CPU (:func:`deterministic`). Steps that render nothing (the
        click-only iterations of :func:`hl.refine`) need none of them, and torch's switch for them
        imports its compiler, about 2 s of a command's start-up.

    The caller tells a finished run from a stopped one by ``state.iteration < iterations``.
    """
    snapshot_every = snapshot_every or max(1, iterations // 6)
    bar = Progress(iterations, state.iteration, desc, progress)
    with stop_on_signal() as stop, (deterministic(device) if exact_kernels else nullcontext()):
        while state.iteration < iterations:
            if snapshot is not None and state.iteration % snapshot_every == 0 and \
                    not any(it == state.iteration for it, _ in state.snapshots):
                state.snapshots.append((state.iteration, snapshot()))
            tick = time.perf_counter()
            loss, similarity = step()
            state.iteration += 1
            state.history.append({"iteration": state.iteration, "loss": loss, "similarity": similarity,
                                  "seconds": time.perf_counter() - tick})
            bar.update(loss, similarity)
            if callback is not None:
                callback(state.iteration, iterations)
            if save is not None and checkpoint_every and state.iteration % checkpoint_every == 0:
                save()
            if stop.is_set():
                break
    bar.close()
    if save is not None:
        save()
    return state


@contextmanager
def deterministic(device: torch.device):
    """On CPU, deterministic kernels (index backward accumulates in a fixed order): same seed, same bits."""
    if device.type != "cpu":
        yield
        return
    import torch.utils.deterministic as det

    previous = (torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled(),
                det.fill_uninitialized_memory)
    torch.use_deterministic_algorithms(True, warn_only=True)
    det.fill_uninitialized_memory = False  # NaN-filling every new tensor costs ~5% of an iteration; not needed
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(previous[0], warn_only=previous[1])
        det.fill_uninitialized_memory = previous[2]


@contextmanager
def stop_on_signal():
    """Turn the first SIGINT/SIGTERM into a flag checked after each iteration; a second one stops at once."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        log.warning("stopping after this iteration (press Ctrl-C again to abort now)")

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
