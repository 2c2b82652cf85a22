"""`hl batch` end to end: local workers and a local Ray instance, against the single-run commands.

One batch of four jobs (three good, one broken mesh) runs once on the local
engine (two workers, one thread each). Its run directories must be
bit-identical to `hl highlight ... --threads 1`, the same batch on Ray must
give the same files, and a Ray task whose worker is killed must be retried.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from hl.cli import main as hl_main

TINY = ["--clip", "hl-tiny:random", "--iterations", "4", "--bank-size", "16", "--primary-view", "20,10",
        "--device", "cpu", "--no-progress"]
#: Files that hold wall-clock times (compared without them).
TIMED = ("log.csv", "checkpoint.safetensors")
BATCH_FILES = ("batch.json", "batch.log")
GOOD = {"top": ("ball.obj", "ball", "top", 0), "bottom": ("ball.obj", "ball", "bottom", 1),
        "side": ("box.obj", "box", "side", 2)}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """jobs.csv with three good jobs and one broken mesh; ground truth for 'top'."""
    import trimesh

    folder = tmp_path_factory.mktemp("batch-inputs")
    ball = trimesh.creation.icosphere(subdivisions=2)
    ball.export(folder / "ball.obj")
    trimesh.creation.box().subdivide().export(folder / "box.obj")
    (folder / "broken.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    np.save(folder / "ball_top.npy", (ball.vertices[:, 1] > 0.3).astype(np.int64))  # per-vertex truth
    rows = ["id,mesh,object,region,seed,truth,truth_label"]
    rows += [f"{job_id},{mesh},{obj},{region},{seed},{'ball_top.npy,1' if job_id == 'top' else ','}"
             for job_id, (mesh, obj, region, seed) in GOOD.items()]
    rows.append("broken,broken.obj,ball,top,0,,")
    (folder / "jobs.csv").write_text("\n".join(rows) + "\n")
    return folder


@pytest.fixture(scope="module")
def local_root(inputs, tmp_path_factory):
    root = tmp_path_factory.mktemp("local") / "out"
    code = hl_main(["batch", str(inputs / "jobs.csv"), "-o", str(root), "--workers", "2", *TINY])
    assert code == 3  # one job failed
    return root


def _results(root: Path) -> dict:
    with open(root / "results.csv", newline="") as f:
        return {row["id"]: row for row in csv.DictReader(f)}


def _files(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p for p in sorted(folder.rglob("*")) if p.is_file()}


def _untimed(path: Path):
    """A file's content without its wall times."""
    if path.name == "log.csv":
        with open(path, newline="") as f:
            return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(f)]
    if path.name == "checkpoint.safetensors":
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as f:
            meta = json.loads(f.metadata()["hl"])
            tensors = {k: f.get_tensor(k) for k in f.keys()}
        for h in meta["history"]:
            h.pop("seconds")
        return meta, {k: v.numpy().tobytes() for k, v in tensors.items()}
    return path.read_bytes()


def assert_same_run(a: Path, b: Path, skip=BATCH_FILES) -> None:
    """Same files with the same bytes (wall times aside)."""
    files_a = {k: v for k, v in _files(a).items() if k not in skip}
    files_b = {k: v for k, v in _files(b).items() if k not in skip}
    assert sorted(files_a) == sorted(files_b)
    for name, path in files_a.items():
        if name.split("/")[-1] in TIMED:
            assert _untimed(path) == _untimed(files_b[name]), name
        else:
            assert path.read_bytes() == files_b[name].read_bytes(), name


def test_three_done_one_failed_with_its_reason(local_root, inputs):
    results = _results(local_root)
    assert list(results) == ["top", "bottom", "side", "broken"]
    assert [results[k]["status"] for k in results] == ["done", "done", "done", "failed"]
    broken = results["broken"]
    assert "face indexes vertex 9, which does not exist" in broken["error"]
    assert str(inputs / "broken.obj") in broken["error"]  # the user's file, not the worker's copy
    assert "\n" not in broken["error"]
    assert "Traceback" in (local_root / "broken" / "batch.log").read_text()
    assert sorted(_files(local_root / "broken")) == ["batch.json", "batch.log"]
    for job_id in GOOD:
        row = results[job_id]
        assert row["iterations"] == "4" and float(row["seconds"]) > 0 and row["output"] == str(local_root / job_id)
        assert 0 <= float(row["region_share"]) <= 1 and row["similarity"]
        record = json.loads((local_root / job_id / "batch.json").read_text())
        assert record["status"] == "done" and record["attempts"] == 1
        assert json.loads((local_root / job_id / "run.json").read_text())["mesh"] == str(inputs / GOOD[job_id][0])
    jsonl = [json.loads(line) for line in (local_root / "results.jsonl").read_text().splitlines()]
    assert [r["id"] for r in jsonl] == list(results) and jsonl[0]["row"] == 2 and jsonl[0]["regions"] == ["top"]
    for path in local_root.rglob("*"):  # nothing names a worker's private folder
        if path.suffix in (".json", ".csv", ".jsonl", ".log"):
            assert "hl-batch-" not in path.read_text(), path


def test_iou_against_the_ground_truth(local_root, inputs):
    p = np.load(local_root / "top" / "probabilities.npy")
    truth = np.load(inputs / "ball_top.npy") == 1
    predicted = p >= 0.5
    expected = (predicted & truth).sum() / (predicted | truth).sum()
    assert float(_results(local_root)["top"]["iou"]) == pytest.approx(expected, abs=1e-6)
    with open(local_root / "iou_by_region.csv", newline="") as f:
        means = list(csv.DictReader(f))
    assert [m["region"] for m in means] == ["top"] and float(means[0]["mean_iou"]) == pytest.approx(expected, abs=1e-6)


def test_outputs_are_bit_identical_to_hl_highlight(local_root, inputs, tmp_path):
    threads = torch.get_num_threads()
    try:
        for job_id, (mesh, obj, region, seed) in GOOD.items():
            used = json.loads((local_root / job_id / "config.json").read_text())["threads"]
            assert used == 1  # 2 cores split between 2 workers... or 1 thread of a 1-core share
            ref = tmp_path / job_id
            assert hl_main(["highlight", str(inputs / mesh), "--object", obj, "--region", region, "--seed", str(seed),
                            "--threads", str(used), "-o", str(ref), *TINY]) == 0
            assert_same_run(local_root / job_id, ref)
    finally:
        torch.set_num_threads(threads)


def test_running_again_skips_done_jobs_and_retries_failed_ones(local_root, inputs, capsys):
    before = {job_id: (local_root / job_id / "probabilities.npy").stat() for job_id in GOOD}
    code = hl_main(["batch", str(inputs / "jobs.csv"), "-o", str(local_root), "--workers", "2", *TINY])
    out = capsys.readouterr().out
    assert code == 3 and "1 to retry, 3 to skip" in out
    for job_id, stat in before.items():
        after = (local_root / job_id / "probabilities.npy").stat()
        assert (after.st_ino, after.st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns)
    assert list(_results(local_root)) == ["top", "bottom", "side", "broken"]
    assert not [p for p in local_root.iterdir() if ".tmp-" in p.name or ".old-" in p.name]


# -- Ray ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ray_session():
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_gives_the_same_files_as_the_local_engine(ray_session, local_root, inputs, tmp_path):
    root = tmp_path / "out"
    code = hl_main(["batch", str(inputs / "jobs.csv"), "-o", str(root), "--ray", "--threads", "1", *TINY])
    assert code == 3
    results = _results(root)
    assert [results[k]["status"] for k in ("top", "bottom", "side", "broken")] == ["done"] * 3 + ["failed"]
    assert results["broken"]["error"] == _results(local_root)["broken"]["error"]
    assert results["top"]["iou"] == _results(local_root)["top"]["iou"]
    for job_id in GOOD:
        assert_same_run(root / job_id, local_root / job_id)


def _ray_task_pids(job_id: str) -> list[int]:
    title = f"ray::hl-batch:{job_id}".encode()
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/cmdline", "rb") as f:
                    if f.read().split(b"\0")[0] == title:
                        pids.append(int(entry))
            except OSError:
                continue
    return pids


def _cpu_seconds(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def _when_running(job_id: str, then) -> threading.Thread:
    """A thread that calls ``then(pid)`` once the Ray task of ``job_id`` has worked for 0.3 s of CPU."""
    def watch():
        deadline = time.monotonic() + 120
        seen = {}  # pid -> CPU seconds it had used when the task started
        while time.monotonic() < deadline:
            for pid in _ray_task_pids(job_id):
                start = seen.setdefault(pid, _cpu_seconds(pid))
                if _cpu_seconds(pid) - start >= 0.3:
                    then(pid)
                    return
            time.sleep(0.01)

    thread = threading.Thread(target=watch)
    thread.start()
    return thread


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds the Ray worker through /proc")
def test_a_killed_ray_task_is_retried(ray_session, local_root, inputs, tmp_path):
    jobs = tmp_path / "jobs.csv"
    lines = (inputs / "jobs.csv").read_text().splitlines()
    jobs.write_text("\n".join(lines[:2]).replace("ball.obj", str(inputs / "ball.obj"))
                    .replace("ball_top.npy", str(inputs / "ball_top.npy")) + "\n")
    killed = []

    def kill(pid):  # well into the job, as if its node were lost
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    killer = _when_running("top", kill)
    code = hl_main(["batch", str(jobs), "-o", str(tmp_path / "out"), "--ray", "--threads", "1", *TINY])
    killer.join()
    assert killed, "never saw the task's worker"
    assert code == 0
    record = json.loads((tmp_path / "out" / "top" / "batch.json").read_text())
    assert record["status"] == "done" and record["attempts"] == 2
    assert not record["worker"].endswith(f":{killed[0]}")
    assert_same_run(tmp_path / "out" / "top", local_root / "top")


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds the Ray worker through /proc")
def test_ctrl_c_on_ray_lets_the_running_job_checkpoint(ray_session, inputs, tmp_path):
    jobs = tmp_path / "jobs.csv"
    jobs.write_text("id,mesh,object,region,seed\n" f"top,{inputs / 'ball.obj'},ball,top,0\n")
    watcher = _when_running("top", lambda pid: os.kill(os.getpid(), signal.SIGINT))  # Ctrl-C to this driver
    code = hl_main(["batch", str(jobs), "-o", str(tmp_path / "out"), "--ray", "--threads", "1", *TINY,
                    "--iterations", "2000", "--checkpoint-every", "100000"])
    watcher.join()
    assert code == 130
    run = json.loads((tmp_path / "out" / "top" / "run.json").read_text())
    assert run["status"] == "interrupted" and 0 < run["iterations_done"] < 2000
    assert (tmp_path / "out" / "top" / "checkpoint.safetensors").is_file()
    assert _results(tmp_path / "out")["top"]["status"] == "interrupted"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.skipif(not (Path(sys.executable).parent / "ray").is_file(), reason="needs the ray command")
def test_joining_a_running_cluster_through_ray_address(local_root, inputs, tmp_path):
    pytest.importorskip("ray")
    port = _free_port()
    head = subprocess.Popen([str(Path(sys.executable).parent / "ray"), "start", "--head", "--port", str(port),
                             "--num-cpus", "1", "--include-dashboard", "false", "--block"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # until the head's GCS listens
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)
        jobs = tmp_path / "jobs.csv"
        jobs.write_text("id,mesh,object,region,seed\n" f"top,{inputs / 'ball.obj'},ball,top,0\n")
        env = dict(os.environ, HF_HUB_OFFLINE="1", RAY_ADDRESS=f"127.0.0.1:{port}")
        done = subprocess.run([sys.executable, "-m", "hl.cli", "batch", str(jobs), "-o", str(tmp_path / "out"),
                               "--ray", "--threads", "1", *TINY], env=env, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
        assert f"Ray engine: 127.0.0.1:{port} (1 CPUs" in done.stderr
        assert_same_run(tmp_path / "out" / "top", local_root / "top")
    finally:
        head.terminate()  # `ray start --block` stops the cluster it started
        head.wait(timeout=60)
