"""Interrupting `hl highlight` and resuming it: nothing lost, same bits as an uninterrupted run.

One run is stopped three ways in turn (SIGINT, then SIGTERM, then SIGKILL
between periodic checkpoints), resumed each time with
``hl highlight --resume``, and must end with probabilities (and a loss
history) identical to a run that was never interrupted (CPU, fixed seed).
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
import trimesh

ITERATIONS = 14
EVERY = 2
ARGS = ["--object", "ball", "--region", "top", "--clip", "hl-tiny:random", "--iterations", str(ITERATIONS),
        "--seed", "3", "--primary-view", "20,10", "--checkpoint-every", str(EVERY), "--bank-size", "32",
        "--no-progress", "--device", "cpu"]
ENV = dict(os.environ, HF_HUB_OFFLINE="1")
HL = [sys.executable, "-c", "import sys; from hl.cli import main; sys.exit(main())"]
TIMEOUT = 300

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


def _start(*argv) -> subprocess.Popen:
    return subprocess.Popen([*HL, *map(str, argv)], env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _checkpoint_iteration(run_dir: Path) -> int | None:
    from safetensors import safe_open

    path = run_dir / "checkpoint.safetensors"
    try:
        with safe_open(str(path), framework="pt") as f:
            return int(json.loads(f.metadata()["hl"])["iteration"])
    except Exception:  # not there yet (the rename is atomic, so never half-written)
        return None


def _wait_for_checkpoint(process: subprocess.Popen, run_dir: Path, after: int) -> int:
    """Block until the run has checkpointed an iteration > ``after``; return it."""
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        it = _checkpoint_iteration(run_dir)
        if it is not None and it > after:
            return it
        if process.poll() is not None:
            pytest.fail(f"run ended (exit {process.returncode}) before checkpointing past {after}:\n"
                        f"{process.stderr.read()}")
        time.sleep(0.02)
    process.kill()
    pytest.fail("no checkpoint appeared in time")


def _finish(process: subprocess.Popen) -> tuple[int, str]:
    _, err = process.communicate(timeout=TIMEOUT)
    return process.returncode, err


def _losses(run_dir: Path) -> list[tuple[int, float]]:
    with open(run_dir / "log.csv") as f:
        return [(int(r["iteration"]), float(r["loss"])) for r in csv.DictReader(f)]


def _check_resumable(run_dir: Path, iteration: int) -> None:
    """The checkpoint restores a field, Adam and the sampling generator at ``iteration``."""
    from hl.checkpoint import load_checkpoint
    from hl.config import config_from_dict
    from hl.field import FieldMLP

    config = config_from_dict(json.loads((run_dir / "config.json").read_text()))
    mlp = FieldMLP(config.field.width, config.field.depth)
    optimizer = torch.optim.Adam(mlp.parameters(), lr=config.optim.lr)
    generator = torch.Generator()
    before = generator.get_state().clone()
    state = load_checkpoint(run_dir / "checkpoint.safetensors", mlp, optimizer, generator)
    assert state.iteration == iteration
    assert [h["iteration"] for h in state.history] == list(range(1, iteration + 1))
    assert len(optimizer.state) == len(list(mlp.parameters()))
    assert not torch.equal(generator.get_state(), before)


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "blob.obj"
    m = trimesh.creation.icosphere(subdivisions=2)
    m.vertices *= [1.0, 0.8, 0.6]
    m.export(path)
    return path


def test_interrupt_resume_matches_uninterrupted(mesh_file, tmp_path):
    reference = tmp_path / "reference"
    uninterrupted = _start("highlight", mesh_file, "-o", reference, *ARGS)  # runs alongside the chain below
    run_dir = tmp_path / "run"

    # 1. Ctrl-C after the first checkpoint: stops after the current iteration, saves everything, exits 130
    first = _start("highlight", mesh_file, "-o", run_dir, *ARGS)
    _wait_for_checkpoint(first, run_dir, after=0)
    first.send_signal(signal.SIGINT)
    code, err = _finish(first)
    assert code == 130, err
    assert "Traceback" not in err
    record = json.loads((run_dir / "run.json").read_text())
    k1 = record["iterations_done"]
    assert record["status"] == "interrupted" and 1 <= k1 < ITERATIONS, err
    assert f"interrupted after iteration {k1}" in err and f"hl highlight --resume {run_dir}" in err
    _check_resumable(run_dir, k1)
    p = np.load(run_dir / "probabilities.npy")  # the outputs so far are all there
    assert p.shape == (len(trimesh.load(mesh_file, process=False).vertices),)
    assert len(_losses(run_dir)) == k1 and (run_dir / "renders" / "final.png").is_file()

    # 2. resume, then SIGTERM: same orderly stop
    second = _start("highlight", "--resume", run_dir, "--no-progress")
    _wait_for_checkpoint(second, run_dir, after=k1)
    second.send_signal(signal.SIGTERM)
    code, err = _finish(second)
    assert code == 130, err
    k2 = json.loads((run_dir / "run.json").read_text())["iterations_done"]
    assert k1 < k2 < ITERATIONS, err
    _check_resumable(run_dir, k2)

    # 3. resume, then SIGKILL: no chance to save, so only the periodic checkpoints survive
    third = _start("highlight", "--resume", run_dir, "--no-progress")
    seen = _wait_for_checkpoint(third, run_dir, after=k2)
    third.kill()
    third.communicate(timeout=TIMEOUT)
    k3 = _checkpoint_iteration(run_dir)
    assert k3 >= seen and k3 % EVERY == 0  # at most EVERY iterations lost
    assert json.loads((run_dir / "run.json").read_text())["status"] == "interrupted"

    # 4. resume to the end
    last = _start("highlight", "--resume", run_dir, "--no-progress")
    code, err = _finish(last)
    assert code == 0, err
    assert f"resuming at iteration {k3}" in err
    code, err = _finish(uninterrupted)
    assert code == 0, err

    record = json.loads((run_dir / "run.json").read_text())
    assert record["status"] == "complete" and record["iterations_done"] == ITERATIONS
    assert np.array_equal(np.load(run_dir / "probabilities.npy"), np.load(reference / "probabilities.npy"))
    assert _losses(run_dir) == _losses(reference)
    assert [i for i, _ in _losses(run_dir)] == list(range(1, ITERATIONS + 1))
    from hl.field import HighlightField

    points = np.random.default_rng(0).normal(size=(50, 3))
    assert np.array_equal(HighlightField.load(run_dir).query(points), HighlightField.load(reference).query(points))
