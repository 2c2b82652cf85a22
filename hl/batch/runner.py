"""The driver of a batch: plan from ROOT, run the jobs on an engine, install what comes back, report.

Plan: every job's folder record (:mod:`hl.batch.store`) decides what happens
to it: no folder -> **run**; done -> **skip**; interrupted -> **resume** (its
files go back to a worker, which continues from the checkpoint); failed ->
**retry** from scratch. A done or interrupted folder made with other
settings (another mesh, prompt, seed, iteration count, ...) stops the batch
before any work, naming the row, rather than being silently mixed in.

Run: jobs go to the engine as it has room; each outcome is installed under
ROOT as it arrives and ``results.csv`` / ``results.jsonl`` are rewritten. A
progress bar shows done, failed, running and the ETA.

Stop: the first Ctrl-C (or SIGTERM) stops scheduling and asks the running
jobs to finish their iteration and checkpoint; they come back
``interrupted``, and the same command later continues them. A second one
makes them stop at once (keeping their last periodic checkpoint); a third
kills the workers.

Exit codes: 0 every job done; 3 some failed (or were stopped by
``--fail-fast``); 130 interrupted; 2 a mistake in the input, before any work.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from ..atomic import write_text_atomic
from ..errors import InputError
from .kinds import get_kind
from .results import (RESULTS_CSV, format_table, region_means, result_row, write_region_means, write_results)
from .store import RECORD_FILE, Store, differences, job_settings, recorded_settings

log = logging.getLogger("hl")

EXIT_DONE = 0
EXIT_SOME_FAILED = 3
EXIT_INTERRUPTED = 130
#: ``--ray`` without an address: start a local Ray instance (or join ``$RAY_ADDRESS``).
RAY_LOCAL = "local"
#: The results table is rewritten at most this often while jobs finish (and always at the end).
TABLE_INTERVAL = 1.0


@dataclass
class BatchOptions:
    """How to run a batch (the ``hl batch`` options that are not per-job settings).

    Attributes
    ----------
    root : Path
        ROOT, where the job folders and the results go.
    ray : str or None
        None for local worker processes; :data:`RAY_LOCAL` or a cluster address for Ray.
    workers : int or None
        Local worker processes (None: :func:`hl.batch.local.auto_workers`).
    threads : int or None
        Torch threads per job (None: the cores split between the local
        workers; 1 per Ray task). Also each Ray task's ``num_cpus``.
    gpus_per_job : float
        Each Ray task's ``num_gpus``.
    retries : int
        Runs again of a job whose worker died.
    fail_fast : bool
        Stop scheduling, and interrupt the running jobs, at the first failure.
    dry_run : bool
        Validate and print the plan; run nothing, write nothing.
    progress : bool
        Show the progress bar.
    """

    root: Path
    ray: str | None = None
    workers: int | None = None
    threads: int | None = None
    gpus_per_job: float = 0.0
    retries: int = 2
    fail_fast: bool = False
    dry_run: bool = False
    progress: bool = True


def _sha256(path: Path) -> str:
    """The file's SHA-256 (as hl.run_dir records it; not imported from there, which would load torch)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def plan(jobs, store: Store, settings: dict, jobs_file: str = "JOBS") -> dict:
    """{job id: (action, record or None)} with action run, skip, resume or retry (module docstring).

    Raises
    ------
    InputError
        A done or interrupted job folder made with other settings than its row asks for.
    """
    actions = {}
    for job in jobs:
        record = store.record(job.id)
        if record is None:
            actions[job.id] = ("run", None)
            continue
        status = record.get("status")
        if status == "failed":
            actions[job.id] = ("retry", record)
            continue
        changed = differences(recorded_settings(record.get("settings") or {}), settings[job.id])
        if changed:
            raise InputError(f"{jobs_file} row {job.row}: {store.folder(job.id)} holds a {status} job made with other "
                             f"settings ({', '.join(changed[:4])} differ); remove that folder to run the job "
                             f"again, or choose another -o")
        actions[job.id] = ("skip", record) if status == "done" else ("resume", record)
    return actions


def _engine_settings(options: BatchOptions, jobs: list) -> tuple[int, int, list, str]:
    """(workers, threads per job, GPUs to share out, description) for the plan."""
    from .local import auto_workers, available_cores, visible_gpus

    if options.ray is not None:
        threads = options.threads or 1
        where = options.ray
        if options.ray == RAY_LOCAL:
            joined = os.environ.get("RAY_ADDRESS")
            where = f"the cluster at $RAY_ADDRESS ({joined})" if joined else "a local Ray instance"
        gpus = f", {options.gpus_per_job:g} GPU" if options.gpus_per_job else ""
        return 0, threads, [], f"Ray on {where}: {threads} CPU{gpus} per job"
    cores = available_cores()
    # pin one GPU per worker only when every job lets its device be chosen (auto or cuda, not cpu or cuda:N)
    gpus = visible_gpus() if jobs and all(j.config.device in ("auto", "cuda") for j in jobs) else []
    workers = options.workers or auto_workers(len(jobs), cores, len(gpus))
    threads = options.threads or max(1, cores // workers)
    on_gpus = f", sharing {len(gpus)} GPU{'s' if len(gpus) != 1 else ''}" if gpus else ""
    return workers, threads, gpus, (f"local engine: {workers} worker process{'es' if workers != 1 else ''} x "
                                    f"{threads} torch thread{'s' if threads != 1 else ''}{on_gpus}")


def _make_engine(options: BatchOptions, workers: int, gpus: list):
    if options.ray is not None:
        from .ray_engine import RayEngine

        return RayEngine(None if options.ray == RAY_LOCAL else options.ray, options.retries, options.gpus_per_job,
                         options.threads or 1)
    from .local import LocalEngine

    return LocalEngine(workers, options.retries, gpus)


def _payload(job, action: str, store: Store, root_display: str) -> dict:
    from ..config import config_to_dict

    from .kinds import get_kind

    kind = get_kind(job.kind)
    return {"id": job.id, "kind": job.kind, "mesh_name": job.mesh.name, "mesh_source": str(job.mesh),
            "out_source": str(Path(root_display) / job.id), "config": config_to_dict(job.config),
            "object": job.object, "regions": list(job.regions), "extra": dict(job.extra),
            "extra_files": kind.files(job) if kind.files is not None else {},
            "previous": store.previous_files(job.id) if action == "resume" else {}}


def score(job, folder: Path) -> dict:
    """IoU of each of the job's regions with its ground-truth part (see :mod:`hl.batch.scoring`)."""
    from ..mesh import load_mesh
    from .scoring import labelling_iou, read_labels, region_iou

    kind = get_kind(job.kind)
    scores = {"truth": str(job.truth), "truth_labels": list(job.truth_labels)}
    try:
        F = load_mesh(job.mesh, report=False).F  # its notes are in the job's log
        labels = read_labels(job.truth)
        maps = kind.probabilities(folder)
        labelling = kind.labelling(folder) if kind.labelling is not None else None
        per_region = {}
        for region, part in zip(job.regions, job.truth_labels):
            entry = {"truth_label": part, "iou": region_iou(maps[region], F, labels, part, job.truth)}
            if labelling is not None:
                face_labels, vertex_labels, names = labelling
                entry["cut_iou"] = labelling_iou(face_labels, vertex_labels, names.index(region), labels, part,
                                                 job.truth)
            per_region[region] = {k: (None if isinstance(v, float) and math.isnan(v) else v)
                                  for k, v in entry.items()}
    except InputError as exc:
        log.warning("job %s (row %d): not scored: %s", job.id, job.row, exc)
        return {**scores, "error": str(exc)}
    values = [e["iou"] for e in per_region.values() if e["iou"] is not None]
    return {**scores, "regions": per_region, "iou": sum(values) / len(values) if values else None}


def _scores_current(job, record: dict) -> bool:
    scores = record.get("scores") or {}
    return scores.get("truth") == str(job.truth) and scores.get("truth_labels") == job.truth_labels


@contextlib.contextmanager
def _counting_signals():
    """SIGINT/SIGTERM increment a counter (read by the loop) instead of raising at a random point."""
    count = [0]
    if threading.current_thread() is not threading.main_thread():
        yield count
        return

    def handler(signum, frame):
        count[0] += 1

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield count
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


class _Batch:
    """State of one ``hl batch`` run: jobs, their records, the results table."""

    def __init__(self, jobs, options: BatchOptions, store: Store, settings: dict, actions: dict):
        self.jobs, self.options, self.store, self.settings = jobs, options, store, settings
        self.by_id = {job.id: job for job in jobs}
        self.actions = {job_id: action for job_id, (action, _) in actions.items()}
        self.records = {job_id: record for job_id, (_, record) in actions.items() if record is not None}
        self.root_display = str(options.root)
        self.submitted: dict[str, float] = {}
        self._table_written = 0.0

    # -- the results table ----------------------------------------------------------------------

    def rows(self) -> list[dict]:
        rows = []
        for job in self.jobs:
            record = self.records.get(job.id)
            if record is not None:
                if not job.truth:
                    record = {**record, "scores": None}
                rows.append(result_row(job, record, str(Path(self.root_display) / job.id)))
        return rows

    def write_table(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._table_written >= TABLE_INTERVAL:
            rows = self.rows()
            write_results(self.options.root, rows)
            means = region_means(rows)
            if means:
                write_region_means(self.options.root, means)
            self._table_written = now

    def refresh_scores(self) -> None:
        """Score done jobs whose ground truth is new or changed since their record was written."""
        for job in self.jobs:
            record = self.records.get(job.id)
            if job.truth and record and record.get("status") == "done" and not _scores_current(job, record):
                record["scores"] = score(job, self.store.folder(job.id))
                write_text_atomic(self.store.folder(job.id) / RECORD_FILE, json.dumps(record, indent=2))

    # -- one finished job -----------------------------------------------------------------------

    def install(self, job_id: str, outcome: dict) -> dict:
        job = self.by_id[job_id]
        previous = self.records.get(job_id) if self.actions[job_id] == "resume" else None

        def describe(folder: Path) -> dict:
            turnaround = time.monotonic() - self.submitted.get(job_id, time.monotonic())
            record = {"id": job.id, "kind": job.kind, "row": job.row, "status": outcome["status"],
                      "seconds": round(outcome.get("seconds", 0.0) + (previous or {}).get("seconds", 0.0), 3),
                      # time outside the job's own run: queueing, start-up, transfer of bytes, installing
                      "overhead": round(max(0.0, turnaround - outcome.get("seconds", 0.0)), 3),
                      "attempts": outcome.get("attempts"), "error": outcome.get("error"),
                      "worker": outcome.get("worker"), "settings": self.settings[job.id]}
            if outcome["status"] != "failed":
                record["summary"] = get_kind(job.kind).summarize(folder)
            if outcome["status"] == "done" and job.truth:
                record["scores"] = score(job, folder)
            return record

        record = self.store.install(job_id, outcome.get("files") or {}, outcome.get("log") or "", describe)
        self.records[job_id] = record
        self.actions[job_id] = "resume" if record["status"] == "interrupted" else "retry"
        return record


def _print_plan(jobs, actions: dict, description: str, options: BatchOptions, jobs_file: str) -> None:
    counts = {a: sum(1 for action, _ in actions.values() if action == a) for a in ("run", "resume", "retry", "skip")}
    print(f"hl batch: {len(jobs)} jobs from {jobs_file} -> {options.root}/ ({description})")
    print(", ".join(f"{n} to {a}" for a, n in counts.items() if n) + (" (dry run: nothing runs)"
                                                                       if options.dry_run else ""))
    if options.dry_run:
        rows = [{"row": j.row, "id": j.id, "kind": j.kind, "mesh": j.mesh.name, "object": j.object,
                 "region(s)": "; ".join(j.regions) or f"prompt: {j.extra.get('prompt', '')}",
                 "seed": j.config.optim.seed,
                 "iterations": j.config.optim.iterations, "clip": j.config.clip, "action": actions[j.id][0]}
                for j in jobs]
        print(format_table(rows))


def _print_summary(batch: _Batch, not_started: int) -> None:
    rows = batch.rows()
    status = [r["status"] for r in rows]
    done, failed, stopped = status.count("done"), status.count("failed"), status.count("interrupted")
    parts = [f"{done} done"] + [f"{n} {w}" for n, w in ((failed, "failed"), (stopped, "interrupted"),
                                                         (not_started, "not started")) if n]
    print(f"hl batch: {len(batch.jobs)} jobs: {', '.join(parts)}; results in {Path(batch.root_display) / RESULTS_CSV}")
    for row in rows:
        if row["status"] == "failed":
            print(f"  failed: {row['id']} (row {row['row']}): {row['error']} (see {row['output']}/batch.log)")
    if stopped or not_started:
        print("  run the same command again to continue" + (" the interrupted jobs from their checkpoints"
                                                             if stopped else ""))
    means = region_means(rows)
    if means:
        print("\nIoU at p >= 0.5, mean per region:\n" + format_table(means))


def run_batch(jobs, options: BatchOptions, jobs_file: str = "JOBS") -> int:
    """Run ``jobs`` (from :func:`hl.batch.jobs.load_jobs`) into ``options.root``; return the exit code.

    Raises
    ------
    InputError
        Before any work: ROOT unusable, or a job folder that conflicts with its row.
    """
    store = Store(options.root)
    store.check()
    hashes: dict = {}
    for job in jobs:
        if job.mesh not in hashes:
            hashes[job.mesh] = _sha256(job.mesh)
    settings = {job.id: job_settings(job, hashes[job.mesh]) for job in jobs}
    actions = plan(jobs, store, settings, jobs_file)  # read-only: a conflict stops here, before ROOT is touched
    to_run = [job for job in jobs if actions[job.id][0] != "skip"]
    workers, threads, gpus, description = _engine_settings(options, to_run)
    if options.dry_run:
        _print_plan(jobs, actions, description, options, jobs_file)
        return EXIT_DONE
    store.open()
    try:
        actions = plan(jobs, store, settings, jobs_file)  # again, after tidying interrupted installations
        to_run = [job for job in jobs if actions[job.id][0] != "skip"]
        for job in to_run:
            if not job.config.threads:
                job.config.threads = threads
        _print_plan(jobs, actions, description, options, jobs_file)
        batch = _Batch(jobs, options, store, settings, actions)
        batch.refresh_scores()
        batch.write_table(force=True)
        code, not_started = _run(batch, to_run, workers, gpus) if to_run else (EXIT_DONE, 0)
        batch.write_table(force=True)
        _print_summary(batch, not_started)
        if code == EXIT_INTERRUPTED:
            return code
        statuses = [batch.records.get(job.id, {}).get("status") for job in jobs]
        return EXIT_DONE if all(s == "done" for s in statuses) else EXIT_SOME_FAILED
    finally:
        store.close()


def _run(batch: _Batch, to_run: list, workers: int, gpus: list) -> tuple[int, int]:
    """The scheduling loop; returns (exit code so far, jobs never started)."""
    from tqdm.auto import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm

    options = batch.options
    pending = deque(to_run)
    level, stopping, interrupted = 0, False, False
    counts = {"done": 0, "failed": 0, "interrupted": 0}
    engine = _make_engine(options, workers, gpus)
    if options.ray is not None:
        log.info("%s", engine.description)
    bar = tqdm(total=len(to_run), desc="batch", unit="job", disable=not options.progress, dynamic_ncols=True,
               file=sys.stderr)
    try:
        with _counting_signals() as signals, logging_redirect_tqdm(loggers=[log]):
            while engine.in_flight() or (pending and not stopping):
                if signals[0] > level:
                    level, stopping, interrupted = signals[0], True, True
                    if level == 1:
                        log.warning("stopping: no new jobs; running jobs finish their iteration and checkpoint "
                                    "(Ctrl-C again to stop them at once)")
                    if level >= 3:
                        log.warning("killing the workers")
                        engine.close(force=True)
                        break
                    engine.interrupt(level)
                while pending and not stopping and engine.has_room():
                    job = pending.popleft()
                    payload = _payload(job, batch.actions[job.id], batch.store, batch.root_display)
                    engine.submit(job.id, payload, job.mesh, job.config.threads)
                    batch.submitted[job.id] = time.monotonic()
                for job_id, outcome in engine.wait(0.5):
                    if outcome["status"] == "not started":
                        pending.appendleft(batch.by_id[job_id])
                        continue
                    record = batch.install(job_id, outcome)
                    counts[record["status"]] += 1
                    bar.set_postfix_str(f"done {counts['done']}, failed {counts['failed']}, running "
                                        f"{engine.running()}", refresh=False)
                    bar.update(1)
                    if record["status"] == "failed":
                        log.warning("job %s (row %d) failed: %s", job_id, batch.by_id[job_id].row, record["error"])
                        if options.fail_fast and not stopping:
                            log.warning("--fail-fast: stopping the batch")
                            stopping = True
                            engine.interrupt(1)
                    batch.write_table()
                bar.set_postfix_str(f"done {counts['done']}, failed {counts['failed']}, running {engine.running()}",
                                    refresh=False)
                bar.refresh()
    finally:
        bar.close()
        engine.close()
    return (EXIT_INTERRUPTED if interrupted else EXIT_DONE), len(pending)
