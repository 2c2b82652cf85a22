"""run.json records the software a run was made with; resuming under other versions warns once."""

import json
import logging
import platform
import shutil
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

import hl


@pytest.fixture(scope="module")
def ball(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "ball.obj"
    trimesh.creation.icosphere(subdivisions=2).export(path)
    return path


def _config(iterations: int):
    config = hl.preset("paper", object="ball", region="top", clip="hl-tiny:random", precision="fp32")
    config.optim.iterations, config.optim.seed, config.views.bank_size = iterations, 3, 16
    return config


@pytest.fixture(scope="module")
def fitted(ball, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("fitted") / "run"
    hl.highlight(ball, config=_config(2), run_dir=run_dir, progress=False)
    return run_dir


@pytest.fixture
def run(fitted, tmp_path):
    """A copy of a 2-iteration run (its checkpoint resumable) for each test to resume or alter."""
    return Path(shutil.copytree(fitted, tmp_path / "run"))


def test_run_json_records_the_versions_in_use(run):
    versions = json.loads((run / "run.json").read_text())["versions"]
    # Each value read here another way than hl reads it (the running interpreter, torch's own attribute).
    assert versions["python"] == platform.python_version()
    assert versions["hl"] == version("hl")
    assert torch.__version__.startswith(versions["torch"])
    assert versions["numpy"] == np.__version__
    assert versions["open_clip_torch"] == version("open_clip_torch")


def test_resume_under_the_same_versions_says_nothing(run, caplog):
    with caplog.at_level(logging.WARNING, logger="hl"):
        hl.resume(run, progress=False, iterations=3)
    assert not [r for r in caplog.records if "other software" in r.getMessage()]


def test_resume_under_other_versions_warns_once_naming_them(run, caplog):
    record = json.loads((run / "run.json").read_text())
    record["versions"].update(torch="1.0.0", numpy="1.0.0")
    (run / "run.json").write_text(json.dumps(record))
    with caplog.at_level(logging.WARNING, logger="hl"):
        resumed = hl.resume(run, progress=False, iterations=3)
    warned = [r.getMessage() for r in caplog.records if "other software" in r.getMessage()]
    assert len(warned) == 1
    assert f"torch 1.0.0 -> {version('torch')}" in warned[0] and f"numpy 1.0.0 -> {np.__version__}" in warned[0]
    assert "python" not in warned[0] and "bit for bit" in warned[0]
    assert resumed.iterations_done == 3  # a warning, not a refusal
    # The record keeps the versions the run started with: the warning repeats on a later resume.
    assert json.loads((run / "run.json").read_text())["versions"]["torch"] == "1.0.0"


def test_a_run_from_before_versions_were_recorded_resumes_quietly(run, caplog):
    record = json.loads((run / "run.json").read_text())
    del record["versions"]
    (run / "run.json").write_text(json.dumps(record))
    with caplog.at_level(logging.WARNING, logger="hl"):
        resumed = hl.resume(run, progress=False, iterations=3)
    assert resumed.iterations_done == 3
    assert not [r for r in caplog.records if "other software" in r.getMessage()]
