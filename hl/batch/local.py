"""The default engine: worker processes on this machine.

Each worker is a long-lived process (started with ``spawn``: a forked torch
process can deadlock on its thread pools) that runs one job at a time
through :func:`hl.batch.worker.execute`, talking to the driver over a pipe:
the same bytes in and bytes out as on Ray, so both engines write the same
files. A worker that dies (killed, out of memory, a crash in native code)
is replaced and its job runs again, up to ``retries`` times, as Ray does.

On a machine with GPUs, jobs that may use CUDA get one worker per GPU
(``--workers auto``), each worker seeing only its own GPU.

Workers sit in their own process group, so a terminal's Ctrl-C reaches only
the driver, which forwards exactly one stop request per press
(:meth:`LocalEngine.interrupt`); and they exit when the driver dies.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_for
from pathlib import Path


def available_cores() -> int:
    """CPU cores this process may use (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def visible_gpus() -> list[str]:
    """The GPUs CUDA would use, found without importing torch: ``$CUDA_VISIBLE_DEVICES``, else the NVIDIA driver's."""
    listed = os.environ.get("CUDA_VISIBLE_DEVICES")
    if listed is not None:
        return [g.strip() for g in listed.split(",") if g.strip() and g.strip() != "-1"]
    folder = Path("/proc/driver/nvidia/gpus")
    return [str(k) for k in range(len(list(folder.iterdir())))] if folder.is_dir() else []


def auto_workers(n_jobs: int, cores: int, gpus: int = 0) -> int:
    """``--workers auto``: one worker per GPU when jobs use GPUs, else one per core; at most one per job."""
    return max(1, min(n_jobs, gpus or cores))


@dataclass
class _Task:
    job_id: str
    payload: dict
    mesh: Path
    attempts: int = 0


@dataclass
class _Worker:
    process: multiprocessing.Process
    conn: object
    gpu: str | None
    task: _Task | None = None


class LocalEngine:
    """Run jobs in ``workers`` local processes.

    Parameters
    ----------
    workers : int
    retries : int
        How many times a job whose worker died is run again.
    """

    def __init__(self, workers: int, retries: int, gpus: list | None = None):
        self.size, self.retries, self.gpus = workers, retries, list(gpus or [])
        self.description = f"local engine: {workers} worker process{'es' if workers != 1 else ''}"
        self._context = multiprocessing.get_context("spawn")
        self._workers: list[_Worker] = []
        self._retry: deque[_Task] = deque()
        self._finished: list = []

    # -- workers ------------------------------------------------------------------------------

    def _start_worker(self) -> _Worker:
        from .worker import local_worker_main

        parent, child = self._context.Pipe()
        used = [w.gpu for w in self._workers]
        gpu = min(self.gpus, key=used.count) if self.gpus else None  # the least used GPU: one each, in turn
        process = self._context.Process(target=local_worker_main, args=(child, os.getpid(), gpu), daemon=True,
                                        name="hl-batch-worker")
        process.start()
        child.close()
        worker = _Worker(process, parent, gpu)
        self._workers.append(worker)
        return worker

    def _idle_worker(self) -> _Worker | None:
        for worker in self._workers:
            if worker.task is None:
                return worker
        return self._start_worker() if len(self._workers) < self.size else None

    def _send(self, worker: _Worker, task: _Task) -> None:
        task.attempts += 1
        worker.task = task
        worker.conn.send((task.payload, task.mesh.read_bytes()))

    # -- the engine interface -----------------------------------------------------------------

    def has_room(self) -> bool:
        """Whether :meth:`submit` would start the job now (a worker is idle or can be started)."""
        self._resend()
        return not self._retry and (any(w.task is None for w in self._workers) or len(self._workers) < self.size)

    def submit(self, job_id: str, payload: dict, mesh: Path, threads: int) -> None:
        """Start a job (call only when :meth:`has_room`); ``threads`` is already in its config."""
        self._send(self._idle_worker(), _Task(job_id, payload, Path(mesh)))

    def in_flight(self) -> int:
        """Jobs submitted and not finished (running, or waiting to run again)."""
        return self.running() + len(self._retry)

    def running(self) -> int:
        """Jobs running in a worker now."""
        return sum(w.task is not None for w in self._workers)

    def wait(self, timeout: float) -> list[tuple[str, dict]]:
        """Outcomes that arrived within ``timeout`` seconds: [(job id, outcome dict)]."""
        busy = [w for w in self._workers if w.task is not None]
        if not busy and not self._retry:
            return self._drain()
        ready = set(wait_for([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout))
        for worker in busy:
            if worker.conn in ready:
                try:
                    outcome = worker.conn.recv()
                except (EOFError, OSError):
                    self._lost(worker)
                    continue
                outcome["attempts"] = worker.task.attempts
                self._finished.append((worker.task.job_id, outcome))
                worker.task = None
            elif worker.process.sentinel in ready:
                self._lost(worker)
        self._resend()
        return self._drain()

    def _drain(self) -> list:
        out, self._finished = self._finished, []
        return out

    def _lost(self, worker: _Worker) -> None:
        """The worker died mid-job: replace it; run the job again or give up on it."""
        task = worker.task
        worker.process.join(timeout=5)
        code = worker.process.exitcode
        self._workers.remove(worker)
        worker.conn.close()
        if task.attempts <= self.retries:
            self._retry.append(task)
            return
        reason = f"signal {-code}" if code is not None and code < 0 else f"exit code {code}"
        self._finished.append((task.job_id, {
            "id": task.job_id, "status": "failed", "files": {}, "seconds": 0.0, "log": "", "worker": "local",
            "attempts": task.attempts,
            "error": f"its worker process died ({reason}) in each of {task.attempts} attempts"}))

    def _resend(self) -> None:
        while self._retry:
            worker = self._idle_worker()
            if worker is None:
                return
            self._send(worker, self._retry.popleft())

    def interrupt(self, level: int) -> None:
        """Ask every running job to stop: once (checkpoint and stop) per call; drop jobs awaiting a retry."""
        self._retry.clear()
        for worker in self._workers:
            if worker.task is not None and worker.process.pid:
                try:
                    os.kill(worker.process.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass

    def close(self, force: bool = False) -> None:
        """Stop the workers: after their jobs, or at once with ``force`` (a kill)."""
        for worker in self._workers:
            try:
                worker.conn.send(None)
            except (OSError, ValueError):
                pass
        for worker in self._workers:
            worker.process.join(timeout=0 if force else 10)
            if worker.process.is_alive():
                worker.process.kill()
                worker.process.join()
            worker.conn.close()
        self._workers.clear()
