"""What runs in a worker: bytes in, one job in a private folder, bytes out.

:func:`execute` is the whole job as both engines run it. It gets the job's
description (a JSON-ready dict: kind, resolved config, prompt, where the mesh
and the output live on the driver's machine), the mesh file's bytes, and
the files of an interrupted earlier attempt; it writes them into a fresh
temporary folder, runs the job's kind there, and returns every file the job
wrote, as bytes. Nothing is read from or written to a shared file system,
so a worker can be any machine that has hl installed.

Stopping: the driver cannot reach into a running job, so each worker process
has a :class:`StopRelay`. A stop request (a SIGINT from the local engine, a
flag polled from Ray) reaches the optimisation loop's own handler, which
finishes the iteration, checkpoints and stops; a second request stops at
once.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import shutil
import signal
import socket
import tempfile
import threading
import time
import traceback
from pathlib import Path, PurePosixPath

from ..errors import InputError

#: Name of the job's log (its captured messages and, for a failure, the traceback) in its folder.
LOG_FILE = "batch.log"


def read_folder(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder``: {relative POSIX path: bytes}."""
    folder = Path(folder)
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def safe_relative(name: str) -> PurePosixPath:
    """``name`` as a relative path that stays inside its folder (ValueError otherwise)."""
    path = PurePosixPath(name)
    if path.is_absolute() or not path.parts or any(part in ("", ".", "..") for part in path.parts):
        raise ValueError(f"refusing file name {name!r} from a worker")
    return path


def write_folder(folder: Path, files: dict[str, bytes]) -> None:
    """Write ``files`` ({relative path: bytes}) under ``folder``."""
    for name, data in files.items():
        path = Path(folder, *safe_relative(name).parts)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


class StopRelay:
    """Carries stop requests to whichever loop in this process can stop gracefully.

    While no loop is running, SIGINT/SIGTERM (or :meth:`request`) only count
    requests. When a loop has installed its own SIGINT handler (the
    highlighter's "finish this iteration, checkpoint, stop"), a watcher
    thread delivers each pending request to it with
    :func:`_thread.interrupt_main`, which calls that handler in the main
    thread as a real signal would.
    """

    def __init__(self, signals=(signal.SIGINT, signal.SIGTERM)):
        self.signals = signals
        self.requested = 0
        self.delivered = 0
        self._previous: dict = {}
        self._done = threading.Event()

    def _on_signal(self, signum, frame) -> None:
        self.requested += 1

    def request(self, level: int) -> None:
        """The driver's stop level: 1 = stop gracefully, 2 = stop now."""
        self.requested = max(self.requested, int(level))

    def reset(self) -> None:
        self.requested = self.delivered = 0

    def __enter__(self) -> "StopRelay":
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._on_signal) for s in self.signals}
        threading.Thread(target=self._deliver, name="hl-batch-stop-relay", daemon=True).start()
        return self

    def __exit__(self, *exc) -> None:
        self._done.set()
        for s, handler in self._previous.items():
            signal.signal(s, handler)

    def _deliver(self) -> None:
        import _thread

        while not self._done.wait(0.05):
            if self.delivered >= self.requested:
                continue
            handler = signal.getsignal(signal.SIGINT)
            if handler in (self._on_signal, signal.default_int_handler, signal.SIG_DFL, signal.SIG_IGN, None):
                continue  # nothing is listening for a graceful stop right now
            self.delivered += 1
            _thread.interrupt_main(signal.SIGINT)


@contextlib.contextmanager
def _captured_output():
    """Collect the job's log messages, warnings, stdout and stderr into one text buffer."""
    buffer = io.StringIO()
    handler = logging.StreamHandler(buffer)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    saved = []
    for name in ("", "hl", "segmentation", "edits"):  # hl's own info lines; only warnings from libraries
        logger = logging.getLogger(name)
        saved.append((logger, logger.handlers[:], logger.level, logger.propagate))
        logger.handlers[:] = [handler]
        logger.setLevel(logging.WARNING if name == "" else logging.INFO)
        logger.propagate = name == ""
    logging.captureWarnings(True)
    try:
        with contextlib.redirect_stdout(buffer), contextlib.redirect_stderr(buffer):
            yield buffer
    finally:
        logging.captureWarnings(False)
        for logger, handlers, level, propagate in saved:
            logger.handlers[:] = handlers
            logger.setLevel(level)
            logger.propagate = propagate


def _error_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if isinstance(exc, InputError):
        return text
    return f"{type(exc).__name__}: {text[:300]}" if text else type(exc).__name__


#: The temporary folder of the job running in this process (removed if the driver dies).
_current_folder: list = []
#: Held while a job folder is made and registered, and for good once the driver is gone: the watcher
#: must not miss a folder made just as it looks, and no new one may follow.
_folder_lock = threading.Lock()


def execute(payload: dict, mesh: bytes, relay: StopRelay | None = None) -> dict:
    """Run one job from bytes; return its outcome and files.

    Parameters
    ----------
    payload : dict
        ``id``, ``kind``, ``mesh_name``, ``mesh_source``, ``out_source``,
        ``config`` (:func:`hl.config.config_to_dict`), ``object``,
        ``regions``, ``extra`` and ``extra_files`` (kind-specific settings and
        files), ``previous`` ({relative path: bytes} of an interrupted
        attempt, or {}).
    mesh : bytes
        The mesh file.
    relay : StopRelay, optional
        Stop requests for this job.

    Returns
    -------
    dict
        ``id``; ``status`` (done, interrupted, failed, or "not started" when a
        stop was requested before it began); ``files`` ({relative path:
        bytes}, empty for a failure); ``seconds``; ``error`` (one line or
        None); ``log`` (text); ``worker`` (host:pid).
    """
    from ..config import config_from_dict
    from .kinds import Work, get_kind

    outcome = {"id": payload["id"], "status": "not started", "files": {}, "seconds": 0.0, "error": None,
               "log": "", "worker": f"{socket.gethostname()}:{os.getpid()}"}
    if relay is not None and relay.requested:
        return outcome
    start = time.perf_counter()
    with _folder_lock:
        folder = Path(tempfile.mkdtemp(prefix="hl-batch-"))
        _current_folder[:] = [folder]
    mesh_path = folder / "input" / payload["mesh_name"]
    out = folder / "out"
    try:
        mesh_path.parent.mkdir()
        mesh_path.write_bytes(mesh)
        out.mkdir()
        write_folder(out, payload.get("previous") or {})
        with _captured_output() as log:
            try:
                config = config_from_dict(payload["config"]).validate()
                work = Work(mesh_path, payload["mesh_source"], out, payload["out_source"], config,
                            payload["object"], list(payload["regions"]),
                            stop_requested=lambda: relay is not None and relay.requested > 0,
                            extra=dict(payload.get("extra") or {}), extra_files=dict(payload.get("extra_files") or {}))
                get_kind(payload["kind"]).run(work)
                outcome["status"] = "done"
            except KeyboardInterrupt:  # hl.Interrupted: stopped after an iteration, checkpoint written
                outcome["status"] = "interrupted"
            except Exception as exc:  # one job's failure is recorded; the batch goes on
                outcome["status"], outcome["error"] = "failed", _error_line(exc)
                traceback.print_exc(file=log)
        if outcome["status"] != "failed":
            outcome["files"] = read_folder(out)
        outcome["log"] = log.getvalue()
    finally:
        _current_folder.clear()
        shutil.rmtree(folder, ignore_errors=True)
    for key in ("error", "log"):  # name the driver's files, not this worker's copies
        if outcome[key]:
            for local, source in ((mesh_path, payload["mesh_source"]), (out, payload["out_source"])):
                for form in {str(local), str(local.resolve())}:
                    outcome[key] = outcome[key].replace(form, source)
    outcome["seconds"] = time.perf_counter() - start
    return outcome


def _exit_with_parent(parent: int) -> None:
    """Watch the driver; if it dies (even by SIGKILL), remove this job's folder and exit."""
    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                _folder_lock.acquire()  # never released: no job folder after this one
                for folder in list(_current_folder):
                    # the job may still be writing into it (and make a subfolder again): until it stays gone
                    for _ in range(100):
                        shutil.rmtree(folder, ignore_errors=True)
                        time.sleep(0.02)
                        if not folder.exists():
                            break
                os._exit(1)

    threading.Thread(target=watch, name="hl-batch-parent-watch", daemon=True).start()


def local_worker_main(conn, parent: int, gpu: str | None = None) -> None:
    """Body of a local worker process: run the jobs that arrive on ``conn`` until told to stop (None).

    ``gpu``: the one GPU this worker may use (before torch is imported, CUDA is told to see only it).
    """
    if hasattr(os, "setpgrp"):
        os.setpgrp()  # a terminal's Ctrl-C reaches the driver only; it forwards one request per press
    if gpu is not None:
        os.environ["CUDA_VISIBLE_DEVICES"] = gpu
    _exit_with_parent(parent)
    import hl.highlighter  # noqa: F401  (torch and friends load now, while the driver plans, not in a job's time)

    with StopRelay() as relay:
        while True:
            try:
                message = conn.recv()
            except EOFError:
                return
            if message is None:
                return
            payload, mesh = message
            relay.reset()
            conn.send(execute(payload, mesh, relay))
