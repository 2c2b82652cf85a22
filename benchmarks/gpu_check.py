"""The one-call GPU check: every CUDA measurement of docs/performance.md, as one Markdown table.

Run through ``benchmarks/gpu_check.sh`` (which also installs carried wheels and hl itself on a bare
machine). Each step runs in its own process with a hard timeout; a step that fails, times out or
cannot run is a row saying so, never an abort. The whole check stops starting steps once its
budget (default 480 s) is spent, and says which steps it skipped.

    python benchmarks/gpu_check.py                 # on a machine with CUDA: the real check
    python benchmarks/gpu_check.py --dry-run       # every step at toy size on the CPU (about a minute)

Logs of every step go to ``--out`` (default: a temporary folder), with the table as ``table.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PY = sys.executable


@dataclass
class Step:
    name: str
    log: str
    """The step's log file in the out folder, without ``.log`` (one per step: two steps' names may begin alike)."""
    command: list
    timeout: float
    summarise: object = None  # callable(log text, out folder) -> str
    env: dict = field(default_factory=dict)


@dataclass
class Setting:
    """What the steps run at: the real check on CUDA or the toy dry run on the CPU."""

    device: str
    small_clip: str
    large_clip: str
    sizes: list
    repeats: int
    iterations: int
    bank: int
    warmup: int
    slack: float
    """Multiplies every step's timeout (a CPU doing the dry run may be slow and shared)."""


REAL = Setting("cuda", "ViT-B-32:random", "ViT-L-14:random", [5000, 1000000], 5, 20, 32, 2, 1.0)
DRY = Setting("cpu", "hl-tiny:random", "hl-tiny:random", [1000], 1, 1, 4, 0, 3.0)


def run_step(step: Step, out: Path, budget_left: float) -> dict:
    """Run one step in its own process group; kill the group at its timeout."""
    timeout = min(step.timeout, budget_left)  # already scaled by the setting's slack
    log = out / f"{step.log}.log"
    start = time.perf_counter()
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **step.env}
    with open(log, "w") as f:
        f.write("$ " + " ".join(map(str, step.command)) + "\n")
        f.flush()
        process = subprocess.Popen([str(c) for c in step.command], cwd=ROOT, env=env, stdout=f,
                                   stderr=subprocess.STDOUT, start_new_session=True)
        try:
            rc = process.wait(timeout=timeout)
            status = "ok" if rc == 0 else f"FAILED (exit {rc})"
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            status = f"TIMEOUT ({timeout:.0f} s)"
    seconds = time.perf_counter() - start
    text = log.read_text(errors="replace")
    try:
        result = step.summarise(text, out) if step.summarise else _last_line(text)
    except Exception as exc:  # a summary that cannot be read is reported, not raised
        result = f"(no summary: {type(exc).__name__}: {exc})"
    if not status.startswith("ok") and not result.startswith("("):
        result = _last_line(text) or result
    return {"step": step.name, "status": status, "s": seconds, "result": result}


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip() and not ln.startswith("$ ")]
    return lines[-1][:200] if lines else ""


def _cell(text: str) -> str:
    return str(text).replace("|", "/").replace("\n", " ")


# -- summaries of each step ----------------------------------------------------------------------

def summarise_env(text: str, out: Path) -> str:
    return " ".join(ln for ln in text.splitlines() if ln.startswith("ENV ")).replace("ENV ", "")[:300]


def summarise_pytest(text: str, out: Path) -> str:
    lines = [ln.strip("= ").strip() for ln in text.splitlines() if " passed" in ln or " failed" in ln
             or " error" in ln or " skipped" in ln or "no tests ran" in ln]
    return lines[-1] if lines else _last_line(text)


def bench_summary(name: str):
    def summarise(text: str, out: Path) -> str:
        rows = json.loads((out / f"{name}.json").read_text())["rows"]
        cells = []
        for r in rows:
            peak = f", peak {r['peak CUDA (GB)']:.2f} GB" if "peak CUDA (GB)" in r else ""
            cells.append(f"{r['faces']} faces {r['precision']}: {r['iteration (s)'] * 1000:.1f} ms/it, "
                         f"CLIP {r['bare CLIP f+b (s)'] * 1000:.1f} ms, ratio {r['ratio']:.2f}{peak}")
        return "; ".join(cells)
    return summarise


def summarise_projection(text: str, out: Path) -> str:
    rows = json.loads((out / "bench_large.json").read_text())["rows"]
    smallest = min(r["faces"] for r in rows)
    cells = [f"{r['precision']}: {r['2500 its: result (min)']:.1f} min" for r in rows if r["faces"] == smallest]
    return f"2500 iterations at {smallest} faces (setup + primary view + 2500 median iterations): " + \
        ", ".join(cells) + " (paper: about 5 min on an A40)"


def summarise_peak(text: str, out: Path) -> str:
    rows = json.loads((out / "bench_peak.json").read_text())["rows"]
    r = rows[0]
    cuda = f"peak CUDA {r['peak CUDA (GB)']:.2f} GB, " if "peak CUDA (GB)" in r else "no CUDA (dry run), "
    return f"{r['faces']} faces, {r['precision']}, bank of {r.get('bank', 'default')} views: {cuda}" \
           f"peak RSS {r['peak RSS (GB)']:.2f} GB, setup {r['setup: load+raster bank (s)']:.1f} s"


def summarise_determinism(text: str, out: Path) -> str:
    rows = json.loads((out / "determinism.json").read_text())
    cells = []
    for r in rows:
        ratio = f", {r['vs default']:.2f}x default" if isinstance(r.get("vs default"), float) else ""
        diff = f", max |Δp| {r['max |Δp|']:.2g}" if isinstance(r["max |Δp|"], float) else ""
        note = f" [{r['note']}]" if r.get("note") not in (None, "-") else ""
        cells.append(f"{r['mode']}: bit-identical {r['bit-identical']}{diff}{ratio}{note}")
    return "; ".join(cells)


def summarise_cli(marker: str):
    def summarise(text: str, out: Path) -> str:
        found = [ln for ln in text.splitlines() if ln.startswith(marker)]
        return found[-1][len(marker):].strip() if found else _last_line(text)
    return summarise


# -- the steps -----------------------------------------------------------------------------------

ENV_PROBE = r"""
import importlib, sys, torch
print("ENV python", sys.version.split()[0], "torch", torch.__version__, "cuda", torch.version.cuda)
print("ENV device", torch.cuda.get_device_name() if torch.cuda.is_available() else "no CUDA")
missing = [m for m in ("hl", "open_clip", "trimesh", "embreex", "maxflow", "scipy", "safetensors", "matplotlib")
           if importlib.util.find_spec(m) is None]
print("ENV missing", ", ".join(missing) or "nothing")
from importlib.metadata import entry_points
kinds = sorted(e.name for e in entry_points(group="hl.batch_jobs"))
print("ENV batch kinds", ", ".join(kinds) or "none (hl not installed: pip install --no-deps -e .)")
if missing or "highlight" not in kinds:
    sys.exit(1)
"""

def segment_step(s: Setting, out: Path) -> None:
    """``hl-segment --regions`` on a generated mesh, on the device; prints a SEGMENT line."""
    import numpy as np

    mesh, result = _mesh(out / "segment_mesh.obj", 5000 if s.device == "cuda" else 1500), out / "segment"
    subprocess.run([PY, "-m", "segmentation.cli", mesh, "--regions", "top", "bottom", "--object", "sphere",
                    "--clip", s.small_clip, "--iterations", str(s.iterations), "--bank-size", str(s.bank),
                    "--device", s.device, "--no-progress", "--no-render", "-o", result, "--overwrite"],
                   cwd=ROOT, check=True)
    labels = np.load(result / "labels.npy")
    config = json.loads(next(result.rglob("config.json")).read_text())
    print(f"SEGMENT {len(labels)} faces labelled, faces per part {np.bincount(labels).tolist()}, "
          f"runs on device {config['device']} in {config['precision']}")


def batch_step(s: Setting, out: Path) -> None:
    """``hl batch`` with local workers (one per GPU), then on Ray with ``--gpus-per-job 0.5`` where Ray is installed."""
    import csv
    import importlib.util

    mesh, jobs = _mesh(out / "batch_mesh.obj", 3000 if s.device == "cuda" else 1200), out / "jobs.csv"
    jobs.write_text(f"mesh,object,region\n{mesh},sphere,top\n{mesh},sphere,bottom\n")
    common = ["--clip", s.small_clip, "--iterations", str(s.iterations), "--bank-size", str(s.bank), "--no-progress"]
    report = []
    for engine, extra in (("local", []), ("ray", ["--ray", "--gpus-per-job", "0.5"])):
        if engine == "ray" and importlib.util.find_spec("ray") is None:
            report.append("ray not installed here, so --gpus-per-job (a Ray option) not run")
            continue
        if engine == "ray" and s.device == "cpu":
            report.append("ray --gpus-per-job not run in the dry run (no GPU to ask for)")
            continue
        root = out / f"batch_{engine}"
        done = subprocess.run([PY, "-m", "hl.cli", "batch", jobs, "-o", root, "--device", s.device, *common, *extra],
                              cwd=ROOT)
        with open(root / "results.csv") as f:
            rows = list(csv.DictReader(f))
        devices = sorted({json.loads(p.read_text())["device"] for p in root.rglob("config.json")})
        report.append(f"{engine}: exit {done.returncode}, {len(rows)} jobs in results.csv, config device {devices}")
    print("BATCH " + "; ".join(report))


def stylize_step(s: Setting, out: Path) -> None:
    """``hl stylize`` (whole mesh, paper preset's 45 CLIP images per iteration) on the device, then a
    ``--resume`` that must change nothing; prints a STYLIZE line."""
    import numpy as np

    mesh, result = _mesh(out / "stylize_mesh.obj", 5000 if s.device == "cuda" else 1000), out / "stylize"
    common = ["--device", s.device, "--no-progress"]
    iterations = max(2, s.iterations)
    start = time.perf_counter()
    subprocess.run([PY, "-m", "hl.cli", "stylize", mesh, "--prompt", "a vase made of marble", "--clip", s.small_clip,
                    "--iterations", str(iterations), "--primary-view", "0,0", "-o", result, "--overwrite", *common],
                   cwd=ROOT, check=True)
    seconds = time.perf_counter() - start
    colors, displacement = np.load(result / "colors.npy"), np.load(result / "displacement.npy")
    before = (result / "styled.ply").read_bytes()
    subprocess.run([PY, "-m", "hl.cli", "stylize", "--resume", result, "--no-progress"], cwd=ROOT, check=True)
    config = json.loads((result / "config.json").read_text())
    record = json.loads((result / "run.json").read_text())
    ok = np.isfinite(colors).all() and np.isfinite(displacement).all()
    print(f"STYLIZE {len(colors)} vertices, {iterations} iterations in {seconds:.1f} s (with setup), "
          f"status {record['status']}, finite outputs {bool(ok)}, max |d| {np.abs(displacement).max():.2g}, "
          f"resume of a finished run unchanged {(result / 'styled.ply').read_bytes() == before}, "
          f"runs on device {config['device']} in {config['precision']}")


def _mesh(path: Path, faces: int) -> Path:
    import trimesh

    sys.path.insert(0, str(HERE))
    from common import bumpy_sphere

    V, F = bumpy_sphere(faces)
    trimesh.Trimesh(V, F, process=False).export(path)
    return path


def steps(s: Setting, out: Path, dry: bool) -> list:
    bench = [PY, HERE / "bench_highlight.py", "--device", s.device, "--precisions", "fp32", "bf16", "fp16",
             "--repeats", s.repeats, "--warmup", s.warmup, "--bank-size", s.bank, "--one-process", "--sizes", *s.sizes]
    device_args = [] if dry else ["--device", s.device]
    # dry run: two quick device-marked tests (the option, the marker and the fixture work); real: all of them
    pytest_select = ["-k", "augment_batch_is_copy_major or batched_warp_gradient"] if dry else []
    pytest_paths = ["tests/hl/test_augment.py"] if dry else ["tests/hl"]  # dry: collect one module, not all
    peak = [PY, HERE / "bench_highlight.py", "--device", s.device, "--precisions", "auto", "--repeats", s.repeats,
            "--warmup", s.warmup, "--sizes", s.sizes[-1], "--json", out / "bench_peak.json"]
    if dry:  # the same bench_highlight run as the first bench step at toy size: read its rows, not run it again
        peak = [PY, "-c", "import shutil, sys; shutil.copy(sys.argv[1], sys.argv[2])", out / "bench_small.json",
                out / "bench_peak.json"]
    internal = [PY, HERE / "gpu_check.py", "--out", out, *(["--dry-run"] if dry else []), "--step"]
    return [
        Step("environment", "environment", [PY, "-c", ENV_PROBE], 60, summarise_env),
        Step("pytest -m device (CUDA)", "pytest",
             [PY, "-m", "pytest", "-q", "-m", "device", "-p", "no:cacheprovider", *device_args, *pytest_select,
              *pytest_paths], 150, summarise_pytest, env={"HL_TEST_DEVICE": s.device}),
        Step(f"bench_highlight {s.small_clip} fp32/bf16/fp16", "bench_small",
             [*bench, "--clip", s.small_clip, "--json", out / "bench_small.json"], 100, bench_summary("bench_small")),
        Step(f"bench_highlight {s.large_clip} fp32/bf16/fp16", "bench_large",
             [*bench, "--clip", s.large_clip, "--json", out / "bench_large.json"], 120, bench_summary("bench_large")),
        Step("projected 2500-iteration ViT-L/14 run", "projected", ["true"], 5, summarise_projection),
        Step(f"peak memory at {s.sizes[-1]} faces (default bank)", "peak", peak, 100, summarise_peak),
        Step("determinism (same seed; deterministic kernels)", "determinism",
             [PY, HERE / "bench_determinism.py", "--device", s.device, "--clip", s.small_clip, "--iterations",
              max(2, s.iterations), "--faces", 5000 if not dry else 1000, "--bank-size", s.bank, "--json",
              out / "determinism.json"], 100, summarise_determinism),
        Step("hl-segment on the device", "segment", [*internal, "segment"], 60, summarise_cli("SEGMENT")),
        Step("hl batch on the device (local workers; Ray --gpus-per-job)", "batch", [*internal, "batch"], 90,
             summarise_cli("BATCH")),
        Step("hl stylize on the device (then --resume of the finished run)", "stylize", [*internal, "stylize"], 90,
             summarise_cli("STYLIZE")),
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dry-run", action="store_true", help="every step at toy size on the CPU")
    parser.add_argument("--out", type=Path, default=None, help="folder for the logs and table.md")
    parser.add_argument("--budget", type=float, default=None,
                        help="seconds for the whole check (default 480; 900 for the dry run on a shared CPU)")
    parser.add_argument("--step", choices=["segment", "batch", "stylize"], help=argparse.SUPPRESS)  # internal: one step
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="hl-gpu-check-"))
    out.mkdir(parents=True, exist_ok=True)
    setting = DRY if args.dry_run else REAL
    if args.budget is None:
        args.budget = 900.0 if args.dry_run else 480.0
    if args.step:
        {"segment": segment_step, "batch": batch_step, "stylize": stylize_step}[args.step](setting, out)
        return 0
    start = time.perf_counter()
    rows = []
    for step in steps(setting, out, args.dry_run):
        step.timeout *= setting.slack
        left = args.budget - (time.perf_counter() - start)
        if left < 10:
            rows.append({"step": step.name, "status": "skipped", "s": 0.0, "result": "the check's time budget is spent"})
            continue
        rows.append(run_step(step, out, left))
        print(f"{rows[-1]['status']:>8}  {rows[-1]['s']:6.1f} s  {step.name}", file=sys.stderr, flush=True)
    total = time.perf_counter() - start
    title = (f"hl GPU check ({'dry run on the CPU, toy sizes' if args.dry_run else 'CUDA'}), "
             f"{total:.0f} s of a {args.budget:.0f} s budget; logs in {out}")
    lines = [f"### {title}", "", "| step | status | s | result |", "|---|---|---|---|"]
    lines += [f"| {_cell(r['step'])} | {_cell(r['status'])} | {r['s']:.1f} | {_cell(r['result'])} |" for r in rows]
    table = "\n".join(lines)
    (out / "table.md").write_text(table + "\n")
    print(table)
    return 0 if all(r["status"] in ("ok", "not run") for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
