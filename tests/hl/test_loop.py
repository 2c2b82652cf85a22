"""hl.loop: the shared optimisation loop (progress modes, snapshots, checkpoints, stop flag)."""

import json

import pytest
import torch

from hl.checkpoint import TrainingState
from hl.loop import Progress, optimise, progress_mode


def _run(iterations, progress="none", **kwargs):
    calls = {"step": 0, "save": [], "snapshot": [], "callback": []}
    state = TrainingState(0, [], [])

    def step():
        calls["step"] += 1
        return -0.1 * calls["step"], 0.1 * calls["step"]

    optimise(step, state, iterations, torch.device("cpu"), progress=progress,
             save=lambda: calls["save"].append(state.iteration),
             snapshot=lambda: calls["snapshot"].append(state.iteration) or torch.zeros(3),
             callback=lambda done, total: calls["callback"].append((done, total)), **kwargs)
    return state, calls


def test_loop_steps_snapshots_and_checkpoints_on_schedule():
    state, calls = _run(10, checkpoint_every=4, snapshot_every=3)
    assert state.iteration == 10 and calls["step"] == 10
    assert [h["iteration"] for h in state.history] == list(range(1, 11))
    assert state.history[2]["loss"] == pytest.approx(-0.3) and state.history[2]["similarity"] == pytest.approx(0.3)
    assert calls["save"] == [4, 8, 10]  # every 4 and once at the end
    assert [it for it, _ in state.snapshots] == [0, 3, 6, 9]
    assert calls["callback"] == [(i, 10) for i in range(1, 11)]


def test_loop_continues_a_resumed_state_without_a_second_snapshot():
    state = TrainingState(3, [{"iteration": i, "loss": 0.0, "similarity": 0.0, "seconds": 0.0} for i in (1, 2, 3)],
                          [(3, torch.zeros(3))])
    steps = []
    optimise(lambda: steps.append(1) or (0.0, 0.0), state, 5, torch.device("cpu"), progress="none",
             snapshot=lambda: torch.ones(3), snapshot_every=3)
    assert len(steps) == 2 and state.iteration == 5 and [it for it, _ in state.snapshots] == [3]


def test_progress_lines_are_json_after_a_fixed_word(capsys):
    _run(3, progress="lines")
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("hl-progress ")]
    records = [json.loads(line[len("hl-progress "):]) for line in lines]
    assert records[0]["done"] == 0 and records[0]["loss"] is None
    assert records[-1]["done"] == 3 and records[-1]["total"] == 3 and records[-1]["desc"] == "highlight"
    assert records[-1]["loss"] == pytest.approx(-0.3)


def test_progress_none_prints_nothing(capsys):
    _run(3, progress="none")
    assert capsys.readouterr().err == ""


def test_progress_modes():
    assert progress_mode(True) == "bar" and progress_mode(False) == "none" and progress_mode("lines") == "lines"
    with pytest.raises(ValueError):
        progress_mode("fancy")
    Progress(2, mode="none").close()


def test_hl_highlight_progress_lines(tmp_path, capsys):
    import trimesh

    from hl.cli import main

    mesh = tmp_path / "ball.obj"
    trimesh.creation.icosphere(subdivisions=2).export(mesh)
    assert main(["highlight", str(mesh), "--object", "ball", "--region", "top", "--clip", "hl-tiny:random",
                 "--iterations", "3", "--bank-size", "4", "--primary-view", "0,0", "--progress", "lines",
                 "-o", str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err
    records = [json.loads(line.split(" ", 1)[1]) for line in err.splitlines() if line.startswith("hl-progress ")]
    assert records and records[-1]["done"] == records[-1]["total"] == 3
    assert "\r" not in err  # no bar drawn besides the lines
