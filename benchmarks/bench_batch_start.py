#!/usr/bin/env python
"""How long ``hl batch`` works in the driver on stylize jobs with ``within`` before and while they run.

Before the first job starts, the driver reads every row's region and checks
it against the row's mesh, then fingerprints it for the job's identity; at
each dispatch it reads it once more to send it. This script builds ``--jobs``
stylize rows on a bumpy sphere of ``--faces`` faces four ways:

* ``one region``  every row: the same mesh, the same probabilities ``.npy``
* ``N regions``   the same mesh, a ``.npy`` of its own per row
* ``N meshes``    a mesh file (a copy) and a ``.npy`` of its own per row
* ``N runs``      the same mesh, a highlight run directory of its own per row (copies of one
                  tiny-CLIP run)

and times, from a fresh process each (median of ``--repeats``):

* ``dry run s``   ``hl batch JOBS -o ROOT --dry-run`` from start to exit: what a user waits for the plan
                  (a real run waits as long before its first job starts)
* ``rows s``      reading and checking the JOBS file (``load_jobs``), in-process
* ``identity s``  every job's settings, as ``batch.json`` keeps them (``job_settings``)
* ``payloads s``  every job's payload, region bytes included, as the driver builds it at dispatch

Compare two versions by running it with each on ``PYTHONPATH`` (the ``hl`` column says which was
imported, by its git commit)::

    flock /tmp/hl-cpu.lock python benchmarks/bench_batch_start.py
    PYTHONPATH=/tmp/hl-old flock /tmp/hl-cpu.lock python benchmarks/bench_batch_start.py
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from common import bumpy_sphere, print_table, timed_command  # noqa: E402

CASES = ("one region", "N regions", "N meshes", "N runs")

# Subprocesses start in a temporary folder, so that PYTHONPATH, not the current folder, picks the hl.
#: Run in a fresh process: time the driver's three reads of every job's region.
_PASSES = """
import json, sys, time
from pathlib import Path
import hl
from hl.batch.jobs import load_jobs
from hl.batch.runner import _payload
from hl.batch.store import Store, job_settings
from hl.run_dir import sha256_of
jobs_file, root = Path(sys.argv[1]), Path(sys.argv[2])
t0 = time.perf_counter()
jobs = load_jobs(jobs_file)
t1 = time.perf_counter()
hashes = {job.mesh: sha256_of(job.mesh) for job in jobs}
settings = [job_settings(job, hashes[job.mesh]) for job in jobs]
t2 = time.perf_counter()
payloads = [_payload(job, "run", Store(root), str(root)) for job in jobs]
t3 = time.perf_counter()
import subprocess
source = Path(hl.__file__).parent.parent
commit = subprocess.run(["git", "-C", str(source), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
print(json.dumps({"hl": commit.stdout.strip() or source.name, "rows": t1 - t0, "identity": t2 - t1,
                  "payloads": t3 - t2}))
"""


def _write_mesh(path: Path, V: np.ndarray, F: np.ndarray) -> None:
    import trimesh

    trimesh.Trimesh(V, F, process=False).export(path)


def _highlight_run(folder: Path, mesh: Path) -> Path:
    run = folder / "run-0"
    command = [sys.executable, "-m", "hl.cli", "highlight", str(mesh), "--object", "ball", "--region", "top",
               "--clip", "hl-tiny:random", "--iterations", "2", "--bank-size", "4", "--no-progress",
               "--device", "cpu", "-o", str(run)]
    timed_command(command, cwd=folder)
    return run


def build_case(folder: Path, case: str, jobs: int, mesh: Path, n_vertices: int, run: Path | None) -> Path:
    """Write the case's JOBS file (and its regions and meshes) into ``folder``; return its path."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    rows = []
    for i in range(jobs):
        row_mesh = mesh
        if case == "N meshes":
            row_mesh = folder / f"mesh-{i}{mesh.suffix}"
            shutil.copy(mesh, row_mesh)
        if case == "N runs":
            within = folder / f"run-{i}"
            shutil.copytree(run, within)
        elif case == "one region" and i > 0:
            within = folder / "region-0.npy"
        else:
            within = folder / f"region-{i}.npy"
            np.save(within, rng.random(n_vertices).astype(np.float32))
        rows.append(f"j{i},{row_mesh},a ball made of style {i},{within},fast\n")
    jobs_file = folder / "jobs.csv"
    jobs_file.write_text("id,mesh,prompt,within,preset\n" + "".join(rows))
    return jobs_file


def measure(jobs_file: Path, repeats: int) -> dict:
    walls, passes = [], []
    for r in range(repeats):
        root = jobs_file.parent / f"root-{r}"
        command = [sys.executable, "-m", "hl.cli", "batch", str(jobs_file), "-o", str(root), "--dry-run",
                   "--clip", "hl-tiny:random", "--device", "cpu"]
        walls.append(timed_command(command, cwd=jobs_file.parent))
        out = subprocess.run([sys.executable, "-c", _PASSES, str(jobs_file), str(root)],
                             cwd=jobs_file.parent, capture_output=True, text=True)
        if out.returncode != 0:
            sys.exit(f"timing the passes failed:\n{out.stderr[-2000:]}")
        passes.append(json.loads(out.stdout.strip().splitlines()[-1]))
    median = {key: statistics.median(p[key] for p in passes) for key in ("rows", "identity", "payloads")}
    return {"hl": passes[0]["hl"], "dry run s": statistics.median(walls), "rows s": median["rows"],
            "identity s": median["identity"], "payloads s": median["payloads"]}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=250_000)
    parser.add_argument("--jobs", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of: {', '.join(CASES)}")
    args = parser.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",")]
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        parser.error(f"unknown case(s): {', '.join(unknown)}")
    with tempfile.TemporaryDirectory(prefix="hl-bench-batch-start-") as tmp:
        tmp = Path(tmp)
        V, F = bumpy_sphere(args.faces)
        mesh = tmp / "ball.ply"
        _write_mesh(mesh, V, F)
        run = _highlight_run(tmp, mesh) if "N runs" in cases else None
        rows = []
        for case in cases:
            jobs_file = build_case(tmp / case.replace(" ", "-"), case, args.jobs, mesh, len(V), run)
            rows.append({"case": case, "jobs": args.jobs, "faces": len(F), **measure(jobs_file, args.repeats)})
    print_table(rows, f"hl batch, stylize jobs with within: the driver's work (median of {args.repeats}, "
                      f"{os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
