"""`hl batch` stopped mid-way: killed (SIGKILL) or interrupted (Ctrl-C), then run again.

Killed: the workers exit with the driver, no job folder is half-written, and
the second run completes every job exactly once. Interrupted: scheduling
stops, the running jobs checkpoint (exit 130), and the second run continues
them to the same bits as an uninterrupted `hl highlight`.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from hl.cli import main as hl_main

HL = [sys.executable, "-c", "import sys; from hl.cli import main; sys.exit(main())"]
TIMEOUT = 300
TINY = ["--clip", "hl-tiny:random", "--bank-size", "16", "--primary-view", "20,10", "--device", "cpu", "--no-progress",
        "--workers", "2"]

pytestmark = pytest.mark.skipif(sys.platform == "win32" or not Path("/proc").is_dir(),
                                reason="POSIX signals; finds processes through /proc")


def _jobs(folder: Path, n: int) -> Path:
    import trimesh

    trimesh.creation.icosphere(subdivisions=2).export(folder / "ball.obj")
    regions = ["top", "bottom", "left", "right"][:n]
    path = folder / "jobs.csv"
    path.write_text("mesh,object,region,seed\n" + "".join(f"ball.obj,ball,{r},{k}\n" for k, r in enumerate(regions)))
    return path


def _start(jobs: Path, root: Path, tmp: Path, *argv) -> subprocess.Popen:
    tmp.mkdir(exist_ok=True)
    env = dict(os.environ, HF_HUB_OFFLINE="1", TMPDIR=str(tmp))  # the workers' private folders go there
    return subprocess.Popen([*HL, "batch", str(jobs), "-o", str(root), *TINY, *map(str, argv)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _results(root: Path) -> list[dict]:
    try:
        with open(root / "results.csv", newline="") as f:
            return list(csv.DictReader(f))
    except OSError:
        return []


def _children(pid: int) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        found.append(int(entry))
            except (OSError, ValueError, IndexError):
                continue
    return found


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _wait_until(condition, process: subprocess.Popen, what: str):
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        if process.poll() is not None:
            pytest.fail(f"batch ended (exit {process.returncode}) before {what}:\n{process.stderr.read()}")
        time.sleep(0.05)
    process.kill()
    pytest.fail(f"timed out waiting for {what}")


def _complete(folder: Path) -> bool:
    record = json.loads((folder / "batch.json").read_text())
    names = ("probabilities.npy", "highlight.ply", "field.safetensors", "field.json", "config.json", "run.json",
             "checkpoint.safetensors", "log.csv", "loss.png", "renders/final.png", "renders/progress.png")
    return record["status"] == "done" and all((folder / n).is_file() for n in names)


def test_killed_driver_then_rerun_completes_every_job_exactly_once(tmp_path):
    jobs, root, tmp = _jobs(tmp_path, 4), tmp_path / "out", tmp_path / "tmp"
    driver = _start(jobs, root, tmp, "--iterations", "40")
    _wait_until(lambda: any(r["status"] == "done" for r in _results(root)), driver, "a first job finished")
    workers = _children(driver.pid)
    assert workers
    driver.send_signal(signal.SIGKILL)
    driver.communicate(timeout=TIMEOUT)
    deadline = time.monotonic() + 20
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in workers), "workers outlived the driver"
    assert not list(tmp.glob("hl-batch-*")), "a dying worker left its private folder behind"

    done_before = {}
    for folder in root.iterdir():
        if folder.is_dir() and not folder.name.startswith("."):
            assert _complete(folder), f"{folder} is half-written"
            done_before[folder.name] = (folder / "probabilities.npy").stat()
    assert done_before and len(done_before) < 4

    rerun = _start(jobs, root, tmp, "--iterations", "40")
    out, err = rerun.communicate(timeout=TIMEOUT)
    assert rerun.returncode == 0, err
    assert f"{4 - len(done_before)} to run, {len(done_before)} to skip" in out
    rows = _results(root)
    assert sorted(r["id"] for r in rows) == ["ball-bottom", "ball-left", "ball-right", "ball-top"]
    assert all(r["status"] == "done" for r in rows)
    for job_id, stat in done_before.items():  # not run a second time
        after = (root / job_id / "probabilities.npy").stat()
        assert (after.st_ino, after.st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns)
    assert all(_complete(root / r["id"]) for r in rows)
    assert not [p for p in root.iterdir() if ".tmp-" in p.name or ".old-" in p.name]


def test_ctrl_c_lets_running_jobs_checkpoint_and_the_rerun_continues_them(tmp_path):
    jobs, root, tmp = _jobs(tmp_path, 3), tmp_path / "out", tmp_path / "tmp"
    settings = ["--iterations", "60", "--checkpoint-every", "1000"]  # only the stop writes a checkpoint
    driver = _start(jobs, root, tmp, *settings)
    _wait_until(lambda: len(list(tmp.glob("hl-batch-*/out/run.json"))) == 2, driver, "two jobs optimising")
    driver.send_signal(signal.SIGINT)
    _, err = driver.communicate(timeout=TIMEOUT)
    assert driver.returncode == 130, err
    rows = {r["id"]: r for r in _results(root)}
    assert sorted(rows) == ["ball-bottom", "ball-top"] and all(r["status"] == "interrupted" for r in rows.values())
    assert not (root / "ball-left").exists()  # never started
    stopped_at = {}
    for job_id in rows:
        run = json.loads((root / job_id / "run.json").read_text())
        assert run["status"] == "interrupted" and (root / job_id / "checkpoint.safetensors").is_file()
        stopped_at[job_id] = run["iterations_done"]
        assert 0 < run["iterations_done"] < 60

    rerun = _start(jobs, root, tmp, *settings)
    out, err = rerun.communicate(timeout=TIMEOUT)
    assert rerun.returncode == 0, err
    assert "1 to run, 2 to resume" in out
    assert [r["status"] for r in _results(root)] == ["done"] * 3
    with open(root / "ball-top" / "log.csv", newline="") as f:
        assert [int(r["iteration"]) for r in csv.DictReader(f)] == list(range(1, 61))

    threads = torch.get_num_threads()
    try:  # continued from the checkpoint: the same bits as a run never interrupted
        reference = tmp_path / "reference"
        assert hl_main(["highlight", str(tmp_path / "ball.obj"), "--object", "ball", "--region", "top", "--seed", "0",
                        "--threads", "1", "-o", str(reference), *TINY[:-2], *settings]) == 0
    finally:
        torch.set_num_threads(threads)
    assert np.array_equal(np.load(root / "ball-top" / "probabilities.npy"), np.load(reference / "probabilities.npy"))
    assert (root / "ball-top" / "field.safetensors").read_bytes() == (reference / "field.safetensors").read_bytes()
