"""How long a click takes: ``hl refine`` from the shell, and successive clicks in one process (the viewer).

Two measurements on one finished run directory (never modified: every
refinement writes a new run directory under a temporary folder):

1. ``hl refine RUN --exclude V`` as a fresh process, ``--repeats`` times:
   the wall time of the whole command, split into the interpreter's imports
   (``python -c "import hl.cli, hl.highlighter, hl.refine.refiner, hl.refine.surface, scipy.sparse.csgraph, trimesh"`` timed alone) and the
   phases the refinement records in its ``run.json`` (``seconds``: load the
   source run, prepare the session: rasteriser, anchors, surface graph and,
   with guided iterations, CLIP and its text embedding; spread the clicks;
   optimise: click-only and guided iterations; write the new run).
2. ``--clicks`` successive ``hl.refine`` calls in one process, each from the
   previous result with one more click (what the viewer's Refine button
   does): the first prepares the session, the others reuse it.

Clicks are drawn once from the run's mask (seeded): "out" clicks on
highlighted vertices and "in" clicks on the others, alternately.

    python benchmarks/bench_refine_latency.py runs/person-arm                       # clicks alone (default)
    python benchmarks/bench_refine_latency.py runs/person-arm --iterations 2       # and 2 guided CLIP iterations

Timings are meant for the exclusive CPU lock (``flock -x /tmp/hl-cpu.lock``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import print_table, speed_probe  # noqa: E402


def pick_clicks(mask: np.ndarray, k: int, seed: int = 0) -> list[tuple[int, bool]]:
    """k (vertex, inside) clicks: "out" on highlighted vertices, "in" on the others, alternately."""
    rng = np.random.default_rng(seed)
    inside, outside = np.flatnonzero(mask), np.flatnonzero(~mask)
    clicks = []
    for i in range(k):
        pool, label = (inside, False) if (i % 2 == 0 and len(inside)) or not len(outside) else (outside, True)
        clicks.append((int(rng.choice(pool)), label))
    return clicks


def time_imports(python: str) -> float:
    begin = time.perf_counter()
    subprocess.run([python, "-c", "import hl.cli, hl.highlighter, hl.refine.refiner, hl.refine.surface, scipy.sparse.csgraph, trimesh"], check=True)
    return time.perf_counter() - begin


def cli_rows(run: Path, clicks, args, scratch: Path) -> list[dict]:
    hl_cmd = [sys.executable, "-m", "hl.cli"]
    rows = []
    for r in range(args.repeats):
        vertex, inside = clicks[r % len(clicks)]
        out = scratch / f"cli-{r}"
        command = hl_cmd + ["refine", str(run), "--include" if inside else "--exclude", str(vertex), "-o", str(out),
                            "--no-progress", "--iterations", str(args.iterations)]
        if args.click_iterations is not None:
            command += ["--click-iterations", str(args.click_iterations)]
        env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)} if args.threads else dict(os.environ)
        imports = time_imports(sys.executable)
        begin = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL, env=env)
        wall = time.perf_counter() - begin
        seconds = json.loads((out / "run.json").read_text())["seconds"]
        opt = json.loads((out / "run.json").read_text())
        history = np.genfromtxt(out / "log.csv", delimiter=",", names=True)
        its = np.atleast_1d(history["seconds"])
        click_its = opt["clicks"]["click_iterations"]
        rows.append({"run": r + 1, "hl refine (s)": wall, "imports (s)": imports,
                     "load (s)": seconds.get("load", 0.0), "prepare (s)": seconds.get("prepare", 0.0),
                     "spread (s)": seconds.get("spread", 0.0),
                     "click-only its": click_its, "click-only (s)": float(its[:click_its].sum()),
                     "guided its": len(its) - click_its, "guided (s)": float(its[click_its:].sum()),
                     "write (s)": seconds.get("write", 0.0),
                     "start-up (s)": wall - float(its.sum())})
    return rows


def session_rows(run: Path, clicks, args) -> list[dict]:
    import logging

    import hl

    logging.getLogger("hl").setLevel(logging.ERROR)
    options = {"iterations": args.iterations}
    if args.click_iterations is not None:
        options["click_iterations"] = args.click_iterations
    source, rows = run, []
    for k, (vertex, inside) in enumerate(clicks, 1):
        begin = time.perf_counter()
        source = hl.refine(source, include=[vertex] if inside else [], exclude=[] if inside else [vertex],
                           progress=False, **options)
        wall = time.perf_counter() - begin
        optimising = sum(h["seconds"] for h in source.history)
        rows.append({"click": k, "hl.refine (s)": wall, "optimising (s)": optimising,
                     "iterations": source.iterations_done, "rest (s)": wall - optimising})
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a finished run directory (read only)")
    parser.add_argument("--iterations", type=int, default=0, help="guided iterations per click (default 0)")
    parser.add_argument("--click-iterations", type=int, default=None, help="click-only iterations (default hl's)")
    parser.add_argument("--repeats", type=int, default=3, help="hl refine commands (default 3)")
    parser.add_argument("--clicks", type=int, default=4, help="successive clicks in one process (default 4)")
    parser.add_argument("--threads", type=int, default=0, help="OMP_NUM_THREADS of the commands (default: unset)")
    args = parser.parse_args()
    import hl

    mask = hl.load_run(args.run).mask
    clicks = pick_clicks(mask, max(args.clicks, args.repeats))
    probe = speed_probe()
    with tempfile.TemporaryDirectory() as scratch:
        if args.repeats:
            rows = cli_rows(args.run, clicks, args, Path(scratch))
            print_table(rows, f"hl refine {args.run.name}: one click, {args.iterations} guided iterations")
        if args.clicks:
            rows = session_rows(args.run, clicks[:args.clicks], args)
            print_table(rows, f"{args.clicks} successive clicks in one process ({args.iterations} guided iterations "
                              f"each; the first prepares the session)")
    print(f"\nmachine speed probe (common.speed_probe: 20 fp32 1024x1024 matrix products): {probe:.2f} s before, "
          f"{speed_probe():.2f} s after")


if __name__ == "__main__":
    main()
