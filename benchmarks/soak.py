"""Soak check: many back-to-back small highlight runs in one process must not leak.

Runs ``hl.highlight`` N times (default 200) through the Python API, each
on a small mesh with the tiny random CLIP (loaded anew every run, as a
script calling ``hl.highlight`` repeatedly would) and, by default, writing
a full run directory that is deleted afterwards. Every ``--every`` runs it
prints resident memory, open file descriptors, live threads and
``gc`` objects, then compares the end with the state after the warm-up
runs. Exit code 1 when memory grew more than ``--max-growth-mb`` or any
file descriptor or thread was left open. Not a CI test (a few minutes).

    python benchmarks/soak.py                      # 200 runs with run directories
    python benchmarks/soak.py --runs 50 --no-run-dir
    python benchmarks/soak.py --interrupt          # every run stopped by an injected Ctrl-C, then resumed
"""

from __future__ import annotations

import argparse
import gc
import os
import resource
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from common import bumpy_sphere, print_table  # noqa: E402


def rss_mb() -> float:
    """Current resident set size in MiB (Linux /proc; peak RSS elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024 * 1024 if sys.platform == "darwin" else 1024)


def open_fds() -> int:
    for folder in ("/proc/self/fd", "/dev/fd"):
        if os.path.isdir(folder):
            return len(os.listdir(folder))
    return -1


def sample(run: int, start: float) -> dict:
    gc.collect()
    return {"run": run, "rss MiB": rss_mb(), "open fds": open_fds(), "threads": threading.active_count(),
            "gc objects": len(gc.get_objects()), "seconds": time.perf_counter() - start}


def one_run(mesh_path: Path, config, work: Path | None, interrupt: bool) -> None:
    import hl
    from hl.highlighter import Interrupted

    run_dir = work / "run" if work is not None else None
    if not interrupt:
        hl.highlight(mesh_path, config=config, run_dir=run_dir, progress=False)
    else:  # stop after the first iteration as Ctrl-C would, then resume to the end
        import signal

        original = hl.Highlighter.step

        def step_then_interrupt(self, *args, **kwargs):
            out = original(self, *args, **kwargs)
            hl.Highlighter.step = original
            signal.raise_signal(signal.SIGINT)  # the loop's handler: stop after this iteration
            return out

        hl.Highlighter.step = step_then_interrupt
        try:
            hl.highlight(mesh_path, config=config, run_dir=run_dir, progress=False)
        except Interrupted:
            hl.resume(run_dir, progress=False)
        finally:
            hl.Highlighter.step = original
    if run_dir is not None:
        shutil.rmtree(run_dir)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--every", type=int, default=20, help="print a sample every N runs")
    parser.add_argument("--warmup", type=int, default=10, help="runs before the baseline sample")
    parser.add_argument("--no-run-dir", action="store_true", help="do not write run directories")
    parser.add_argument("--interrupt", action="store_true", help="interrupt every run after one iteration, resume")
    parser.add_argument("--max-growth-mb", type=float, default=64.0)
    args = parser.parse_args(argv)
    if args.interrupt and args.no_run_dir:
        parser.error("--interrupt needs run directories (resume reads them)")

    import hl
    import trimesh

    work = Path(tempfile.mkdtemp(prefix="hl-soak-"))
    V, F = bumpy_sphere(600)
    mesh_path = work / "mesh.obj"
    trimesh.Trimesh(V, F, process=False).export(mesh_path)
    config = hl.preset("paper", object="sphere", region="bump", clip="hl-tiny:random", device="cpu")
    config.optim.iterations = max(args.iterations, 2 if args.interrupt else 1)
    config.views.primary_view = (0.3, 0.2)
    config.views.bank_size = 16
    config.render.resolution = 112
    import logging

    logging.getLogger("hl").setLevel(logging.ERROR)  # the random-weights warning, 200 times
    logging.getLogger().setLevel(logging.ERROR)  # and open_clip's "no pretrained weights"

    start = time.perf_counter()
    rows = [sample(0, start)]
    baseline = None
    try:
        for run in range(1, args.runs + 1):
            one_run(mesh_path, config, None if args.no_run_dir else work, args.interrupt)
            if run == args.warmup:
                baseline = sample(run, start)
            if run % args.every == 0 or run == args.runs:
                rows.append(sample(run, start))
                print(f"run {run}: rss {rows[-1]['rss MiB']:.0f} MiB, fds {rows[-1]['open fds']}, "
                      f"threads {rows[-1]['threads']}", file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    mode = ("no run dir" if args.no_run_dir else "run dir") + (", interrupted + resumed" if args.interrupt else "")
    print_table(rows, f"soak: {args.runs} runs of hl.highlight ({config.optim.iterations} iterations, {mode})")
    end = rows[-1]
    baseline = baseline or rows[0]
    growth = end["rss MiB"] - baseline["rss MiB"]
    leaked_fds = end["open fds"] - baseline["open fds"]
    leaked_threads = end["threads"] - baseline["threads"]
    print(f"\nafter warm-up (run {baseline['run']}) -> end (run {end['run']}): rss {growth:+.1f} MiB, "
          f"fds {leaked_fds:+d}, threads {leaked_threads:+d}, "
          f"gc objects {end['gc objects'] - baseline['gc objects']:+d}")
    ok = growth <= args.max_growth_mb and leaked_fds <= 0 and leaked_threads <= 0
    print("OK: no growth" if ok else "FAIL: resources grow with the number of runs")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
