"""benchmarks/gpu_check.sh --dry-run runs every step of the GPU check at toy size on the CPU, so it cannot rot."""

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
STEPS = ("environment", "pytest -m device", "bench_highlight hl-tiny:random", "projected 2500-iteration",
         "peak memory at", "determinism", "hl-segment on the device", "hl batch on the device",
         "hl stylize on the device")


def test_the_dry_run_gives_one_row_per_step_and_every_step_passes(tmp_path):
    done = subprocess.run(["bash", str(ROOT / "benchmarks" / "gpu_check.sh"), "--dry-run", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=1200)
    table = (tmp_path / "table.md").read_text()
    assert done.stdout.strip().endswith(table.strip())  # the table is what the command prints
    rows = [line.split("|")[1:-1] for line in table.splitlines() if line.startswith("| ") and "---" not in line][1:]
    names = [r[0].strip() for r in rows]
    for step in STEPS:
        assert any(name.startswith(step) for name in names), (step, names)
    status = {r[0].strip(): r[1].strip() for r in rows}
    assert all(s in ("ok", "not run") for s in status.values()), (status, done.stderr[-3000:])
    results = {r[0].strip(): r[3] for r in rows}
    assert "passed" in next(v for k, v in results.items() if k.startswith("pytest"))
    assert "ratio" in next(v for k, v in results.items() if k.startswith("bench_highlight"))
    assert "bit-identical True" in next(v for k, v in results.items() if k.startswith("determinism"))
    logs = sorted(tmp_path.glob("*.log"))  # each step keeps its own log: none overwrites another's
    assert len(logs) == len(rows), [p.name for p in logs]
    assert all(p.read_text().startswith("$ ") for p in logs)
    assert done.returncode == 0
