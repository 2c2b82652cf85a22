"""``hl batch JOBS -o ROOT``: run many highlight (and segmentation) jobs, locally or on Ray.

Imports nothing heavy at module level: ``hl --help`` builds this parser.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError

RAY_LOCAL = "local"  # == hl.batch.runner.RAY_LOCAL (not imported: keep `hl --help` light)

DESCRIPTION = """\
Run every job of a JOBS file (CSV or JSONL, one job per row: mesh, object, and
region or regions; optional id, seed, iterations, preset, clip, up,
primary_view, truth, truth_label) into ROOT/<id>/: the run directory that
hl highlight writes, or for a 'regions' row the folder hl-segment --regions
writes. ROOT/results.csv and results.jsonl list every finished job; with
ground truth (truth, truth_label) each job gets its IoU at p >= 0.5 and the end
of the run prints the mean per region name.

Running the same command again skips finished jobs, continues interrupted ones
from their checkpoints and retries failed ones. Ctrl-C stops scheduling and
lets running jobs checkpoint.

Exit codes: 0 every job done; 3 some jobs failed (each one's reason is in
results.csv, its traceback in ROOT/<id>/batch.log); 130 interrupted; 2 a
problem with the input (reported before any work starts).

Example:  hl batch jobs.csv -o runs/batch --clip ViT-B-32:openai --iterations 500
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``hl batch``."""
    from ..cli_options import add_highlight_options

    parser.add_argument("jobs", nargs="?", metavar="JOBS", help="the jobs: a .csv or .jsonl file, one job per row")
    parser.add_argument("-o", "--output", metavar="ROOT", help="folder for the job folders and the results "
                                                               "(created if missing)")
    engine = parser.add_argument_group("engine")
    engine.add_argument("--workers", metavar="N|auto", default=None,
                        help="local worker processes (default auto: one per core, at most one per job); the torch "
                             "threads per job are the cores divided between them")
    engine.add_argument("--ray", nargs="?", const=RAY_LOCAL, default=None, metavar="ADDRESS",
                        help="run each job as a Ray task: on a local Ray instance, or the cluster at ADDRESS "
                             "(or at $RAY_ADDRESS); needs pip install -e \".[ray]\"")
    engine.add_argument("--gpus-per-job", type=float, default=None, metavar="F",
                        help="GPUs each Ray task asks for (e.g. 1, or 0.5 to run two jobs per GPU; default 0)")
    engine.add_argument("--retries", type=int, default=2, metavar="N",
                        help="run a job again up to N times when its worker dies (default 2)")
    running = parser.add_argument_group("running")
    running.add_argument("--fail-fast", action="store_true",
                         help="at the first failed job, stop scheduling and interrupt the running ones")
    running.add_argument("--dry-run", action="store_true", help="only validate JOBS and print the plan")
    add_highlight_options(parser, "defaults for every job (the options of hl highlight; a JOBS column overrides "
                                  "the option of the same name)")


def _workers(text: str | None) -> int | None:
    if text is None or text == "auto":
        return None
    try:
        workers = int(text)
    except ValueError:
        raise InputError(f"--workers '{text}': expected a number or auto") from None
    if not 1 <= workers <= 1024:
        raise InputError(f"--workers must lie in [1, 1024], got {workers}")
    return workers


def run(args: argparse.Namespace) -> int:
    """``hl batch``: returns the exit code (see DESCRIPTION)."""
    if args.jobs is None and args.ray not in (None, RAY_LOCAL) and Path(args.ray).suffix.lower() in (
            ".csv", ".jsonl", ".ndjson"):
        args.jobs, args.ray = args.ray, RAY_LOCAL  # `hl batch --ray jobs.csv`: argparse gave JOBS to --ray
    if args.jobs is None:
        raise InputError("give the JOBS file (a .csv or .jsonl, one job per row), e.g. hl batch jobs.csv -o runs/")
    if not args.output:
        raise InputError("give -o ROOT, the folder for the job folders and the results")
    workers = _workers(args.workers)
    if args.ray is not None and args.workers is not None:
        raise InputError("--workers sizes the local engine; with --ray the cluster's resources decide how many "
                         "jobs run at once (--threads and --gpus-per-job size each job)")
    if args.gpus_per_job is not None and args.ray is None:
        raise InputError("--gpus-per-job is a Ray resource request; add --ray (local workers use --device)")
    gpus = args.gpus_per_job or 0.0
    if not 0 <= gpus <= 64:
        raise InputError(f"--gpus-per-job must lie in [0, 64], got {args.gpus_per_job}")
    if not 0 <= args.retries <= 100:
        raise InputError(f"--retries must lie in [0, 100], got {args.retries}")
    if args.threads is not None and not 1 <= args.threads <= 1024:
        raise InputError(f"--threads must lie in [1, 1024], got {args.threads}")
    if args.ray is not None:
        from .ray_engine import import_ray

        import_ray()  # a missing extra is one line, before anything else happens
    from .jobs import load_jobs
    from .runner import BatchOptions, run_batch

    jobs = load_jobs(args.jobs, args)
    options = BatchOptions(root=Path(args.output), ray=args.ray, workers=workers, threads=args.threads,
                           gpus_per_job=gpus, retries=args.retries, fail_fast=args.fail_fast, dry_run=args.dry_run,
                           progress=not args.no_progress)
    return run_batch(jobs, options, args.jobs)
