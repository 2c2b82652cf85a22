#!/usr/bin/env python
"""Throughput of ``hl batch``: N small jobs as sequential commands, on local workers, and on Ray.

The same ``--jobs`` highlight jobs (a bumpy sphere of ``--faces`` faces, one
prompt each, ``--iterations`` iterations, a 16-view bank, the tiny random
CLIP unless ``--clip`` says otherwise) run four ways, each from a fresh
process as a user would start it:

* ``sequential``  one ``hl highlight`` command after another (``--threads`` = all cores)
* ``local w1``    ``hl batch --workers 1`` (one worker, all cores)
* ``local w2``    ``hl batch --workers 2`` (two workers, the cores split between them)
* ``ray``         ``hl batch --ray`` (a local Ray instance started by the command, one core per task)

Columns:

* ``wall s``        the whole command(s), start-up included; ``jobs/h`` = jobs / wall
* ``job s``         median time a job spent inside its worker (``batch.json`` ``seconds``: CLIP load, view
                    bank, iterations, writing the run directory)
* ``overhead/job``  median time a job spent outside its run (``batch.json`` ``overhead``: scheduling,
                    its bytes to the worker and back, installing its folder under ROOT)
* ``overhead %``    overhead/job as a share of job s
* ``start s``       the rest of the wall time: a one-time cost (worker processes, imports, Ray), =
                    wall - (sum of job s and overhead) / workers
* ``MB/job``        bytes that travel per job (mesh in, run directory out)

The sequential commands have no worker: their job s is taken from ``local w1``
(same thread count) and their overhead/job is a command's wall time minus it
(interpreter start, imports). Run under the CPU lock, e.g.::

    flock /tmp/hl-cpu.lock python benchmarks/bench_batch.py
    flock /tmp/hl-cpu.lock python benchmarks/bench_batch.py --only ray --iterations 100
    python benchmarks/bench_batch.py --clip ViT-L-14:random --device cuda --only "local w1,ray" --gpus-per-job 0.5
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from common import bumpy_sphere, print_table, timed_command  # noqa: E402

HL = [sys.executable, "-m", "hl.cli"]
REGIONS = ["top", "bottom", "left side", "right side", "front", "back", "middle", "tip"]


def _records(root: Path, ids) -> list[dict]:
    return [json.loads((root / i / "batch.json").read_text()) for i in ids]


def _megabytes(folder: Path) -> float:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) / 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=8)
    parser.add_argument("--faces", type=int, default=5000)
    parser.add_argument("--iterations", type=int, default=30)
    parser.add_argument("--clip", default="hl-tiny:random")
    parser.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    parser.add_argument("--gpus-per-job", type=float, default=0.0,
                        help="the ray row's --gpus-per-job, e.g. 1 or 0.5 with --device cuda (default 0)")
    parser.add_argument("--only", default="sequential,local w1,local w2,ray",
                        help="comma-separated subset of: sequential, local w1, local w2, ray")
    args = parser.parse_args()
    import trimesh

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    common = ["--clip", args.clip, "--iterations", str(args.iterations), "--bank-size", "16", "--primary-view",
              "20,10", "--device", args.device, "--no-progress"]
    wanted = [w.strip() for w in args.only.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        V, F = bumpy_sphere(args.faces)
        trimesh.Trimesh(V, F, process=False).export(tmp / "blob.obj")
        regions = [REGIONS[k % len(REGIONS)] + ("" if k < len(REGIONS) else f" {k}") for k in range(args.jobs)]
        ids = [f"job{k}" for k in range(args.jobs)]
        (tmp / "jobs.csv").write_text("id,mesh,object,region,seed\n" + "".join(
            f"{i},blob.obj,blob,{r},{k}\n" for k, (i, r) in enumerate(zip(ids, regions))))
        rows, w1_job = [], None
        for name, workers, extra in (("local w1", 1, ["--workers", "1"]), ("local w2", 2, ["--workers", "2"]),
                                     ("ray", cores, ["--ray", "--threads", "1"]
                                      + (["--gpus-per-job", str(args.gpus_per_job)] if args.gpus_per_job else []))):
            if name not in wanted and not (name == "local w1" and "sequential" in wanted):
                continue
            root = tmp / name.replace(" ", "_")
            wall = timed_command([*HL, "batch", str(tmp / "jobs.csv"), "-o", str(root), *extra, *common], env)
            records = _records(root, ids)
            job_s = statistics.median(r["seconds"] for r in records)
            overhead = statistics.median(r["overhead"] for r in records)
            if name == "local w1":
                w1_job = job_s
            if name not in wanted:
                continue
            busy = sum(r["seconds"] + r["overhead"] for r in records) / workers
            rows.append({"engine": name, "workers": workers, "wall s": wall, "jobs/h": args.jobs * 3600 / wall,
                         "job s": job_s, "overhead/job s": overhead, "overhead %": 100 * overhead / job_s,
                         "start s": wall - busy,
                         "MB/job": _megabytes(root / ids[0]) + (tmp / "blob.obj").stat().st_size / 1e6})
        if "sequential" in wanted:
            (tmp / "seq").mkdir()
            walls = [timed_command([*HL, "highlight", str(tmp / "blob.obj"), "--object", "blob", "--region", r, "--seed",
                             str(k), "--threads", str(cores), "-o", str(tmp / "seq" / i), *common], env)
                     for k, (i, r) in enumerate(zip(ids, regions))]
            wall = sum(walls)
            overhead = statistics.median(walls) - w1_job
            rows.insert(0, {"engine": "sequential", "workers": 1, "wall s": wall, "jobs/h": args.jobs * 3600 / wall,
                            "job s": w1_job, "overhead/job s": overhead, "overhead %": 100 * overhead / w1_job,
                            "start s": 0.0, "MB/job": 0.0})
    print_table(rows, f"{args.jobs} jobs, {args.faces}-face mesh, {args.iterations} iterations, --clip {args.clip}, "
                      f"--device {args.device}, {cores} cores")


if __name__ == "__main__":
    main()
