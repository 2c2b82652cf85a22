"""The Ray engine: every job is a Ray task (``--ray``, ``--ray ADDRESS``, or ``--ray`` with ``RAY_ADDRESS``).

A task asks Ray for ``num_cpus`` = the job's torch threads and ``num_gpus`` =
``--gpus-per-job`` (0.5 packs two jobs on a GPU), so Ray places the jobs on
the cluster's machines; the driver keeps as many tasks in flight as the
cluster's resources fit. The driver puts each mesh's bytes into Ray's object
store once; the task runs :func:`hl.batch.worker.execute` and returns the
run directory's files as bytes, which the driver installs under ROOT: no
shared file system is needed, only hl installed on every node. When a worker
or a node dies, Ray runs the task again (``max_retries`` = ``--retries``);
the lost attempt had written nothing under ROOT.

Stopping: a small actor (:class:`_Board`) holds the driver's stop level;
each task polls it and passes it to its :class:`~hl.batch.worker.StopRelay`,
so a Ctrl-C on the driver lets running jobs checkpoint and makes tasks that
had not started yet return at once. The board also counts attempts per job.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from collections import OrderedDict
from pathlib import Path

from ..errors import InputError

log = logging.getLogger("hl")

INSTALL_HINT = 'pip install -e ".[ray]" (or pip install "ray>=2.9")'
#: How many meshes' bytes stay in the object store for jobs still to be submitted.
_MESH_CACHE = 8


def import_ray():
    """The ``ray`` module, or InputError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise InputError(f"--ray needs Ray, an optional extra of hl: {INSTALL_HINT}") from None
    return ray


class _Board:
    """Ray actor: the driver's stop level, and how often each job's task started."""

    def __init__(self):
        self.level = 0
        self.starts: dict[str, int] = {}

    def start(self, job_id: str) -> int:
        self.starts[job_id] = self.starts.get(job_id, 0) + 1
        return self.level

    def stop(self, level: int) -> None:
        self.level = max(self.level, level)

    def stop_level(self) -> int:
        return self.level

    def attempts(self) -> dict:
        return dict(self.starts)


def hl_batch_job(payload: dict, mesh: bytes, board) -> dict:
    """One job, as a Ray task (runs on a cluster worker)."""
    import ray

    from .worker import StopRelay, execute

    done = threading.Event()
    with StopRelay(signals=(signal.SIGINT,)) as relay:  # SIGTERM stays Ray's (how it shuts workers down)
        relay.request(ray.get(board.start.remote(payload["id"])))

        def poll():
            while not done.wait(1.0):
                try:
                    relay.request(ray.get(board.stop_level.remote()))
                except Exception:  # the driver went away; Ray ends this task
                    return

        threading.Thread(target=poll, name="hl-batch-stop-poll", daemon=True).start()
        try:
            return execute(payload, mesh, relay)
        finally:
            done.set()


class RayEngine:
    """Run jobs as Ray tasks.

    Parameters
    ----------
    address : str or None
        A cluster to join (``HOST:PORT``, ``ray://HOST:10001``, or ``auto`` for
        the one ``ray start`` runs on this machine); None joins ``$RAY_ADDRESS``
        when set, else starts a new local Ray instance. A Ray session that
        this process already started is used as it is.
    retries : int
        ``max_retries`` of each task (runs after a worker or node died).
    gpus_per_job : float
        ``num_gpus`` of each task.
    threads : int
        ``num_cpus`` of each task (its torch threads).
    """

    def __init__(self, address: str | None, retries: int, gpus_per_job: float, threads: int = 1):
        ray = import_ray()
        self._ray = ray
        self._started_here = not ray.is_initialized()
        target = None
        if self._started_here:
            target = address or os.environ.get("RAY_ADDRESS") or None
            try:  # "local": a new instance, even where `ray start` left a cluster running (join it with auto)
                ray.init(address=target or "local", include_dashboard=False, log_to_driver=False)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
                raise InputError(f"--ray: could not connect to the Ray cluster at {target} ({first})") from None
        resources = ray.cluster_resources()
        where = target or ("a local Ray instance" if self._started_here else "the running Ray session")
        self.description = (f"Ray engine: {where} ({resources.get('CPU', 0):g} CPUs, "
                            f"{resources.get('GPU', 0):g} GPUs)")
        self.gpus_per_job, self.threads = gpus_per_job, threads
        if gpus_per_job and not resources.get("GPU"):
            log.warning("--gpus-per-job %g: the Ray cluster has no GPUs now; jobs wait until GPU nodes join",
                        gpus_per_job)
        self._capacity = (1, float("-inf"))
        self._board = ray.remote(num_cpus=0)(_Board).remote()
        self._task = ray.remote(max_retries=retries, retry_exceptions=False)(hl_batch_job)
        self._refs: dict = {}
        self._meshes: OrderedDict = OrderedDict()
        self._attempts: dict = {}

    def capacity(self) -> int:
        """How many jobs the cluster can run at once now (re-read every few seconds: clusters grow and shrink)."""
        now = time.monotonic()
        if now - self._capacity[1] > 5.0:
            resources = self._ray.cluster_resources()
            fits = [resources.get("CPU", 0.0) / self.threads]
            if self.gpus_per_job:
                fits.append(resources.get("GPU", 0.0) / self.gpus_per_job)
            self._capacity = (max(1, int(min(fits) + 1e-9)), now)
        return self._capacity[0]

    def has_room(self) -> bool:
        """Submit no more than the cluster can start: a Ctrl-C then has no queue to drain."""
        return len(self._refs) < self.capacity()

    def _mesh_ref(self, mesh: Path):
        if mesh not in self._meshes:
            self._meshes[mesh] = self._ray.put(mesh.read_bytes())
            if len(self._meshes) > _MESH_CACHE:  # tasks already submitted keep their mesh alive
                self._meshes.popitem(last=False)
        self._meshes.move_to_end(mesh)
        return self._meshes[mesh]

    def submit(self, job_id: str, payload: dict, mesh: Path, threads: int) -> None:
        options = {"num_cpus": threads, "num_gpus": self.gpus_per_job, "name": f"hl-batch:{job_id}"}
        ref = self._task.options(**options).remote(payload, self._mesh_ref(Path(mesh)), self._board)
        self._refs[ref] = job_id

    def in_flight(self) -> int:
        """Jobs submitted and not finished (queued in Ray or running)."""
        return len(self._refs)

    def running(self) -> int:
        """Jobs whose task has started."""
        return sum(1 for job_id in self._refs.values() if job_id in self._attempts)

    def wait(self, timeout: float) -> list[tuple[str, dict]]:
        ray = self._ray
        if not self._refs:
            return []
        ready, rest = ray.wait(list(self._refs), num_returns=1, timeout=timeout)  # back as soon as one is done
        if ready and rest:
            ready += ray.wait(rest, num_returns=len(rest), timeout=0)[0]
        self._attempts = ray.get(self._board.attempts.remote())
        out = []
        for ref in ready:
            job_id = self._refs.pop(ref)
            attempts = self._attempts.get(job_id, 0)
            try:
                outcome = ray.get(ref)
            except ray.exceptions.TaskCancelledError:
                outcome = {"id": job_id, "status": "not started"}
            except ray.exceptions.RayError as exc:  # the task's worker or node died, retries used up
                first = (str(exc).strip().splitlines() or [""])[0][:200]
                outcome = {"id": job_id, "status": "failed", "files": {}, "seconds": 0.0, "log": str(exc),
                           "worker": "ray", "error": f"its Ray task failed in each of {attempts} attempts "
                                                     f"({type(exc).__name__}: {first})"}
            outcome["attempts"] = attempts
            out.append((job_id, outcome))
        return out

    def interrupt(self, level: int) -> None:
        self._board.stop.remote(level)

    def close(self, force: bool = False) -> None:
        if force:
            for ref in self._refs:
                self._ray.cancel(ref, force=True)
        self._refs.clear()
        if self._started_here and self._ray.is_initialized():
            self._ray.shutdown()
