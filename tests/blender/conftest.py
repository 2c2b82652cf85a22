"""Running Blender for the add-on's tests: skip where Blender is absent, else one process per script."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
BLENDER = shutil.which("blender")
#: Blender startup plus every hl command a script runs (each a few seconds to a minute on a busy 2-core CPU).
TIMEOUT = 900


def hl_command(*args) -> subprocess.CompletedProcess:
    """Run this venv's ``hl`` (the one the add-on zip records) with HF_HUB_OFFLINE=1."""
    hl = Path(sys.executable).with_name("hl")
    return subprocess.run([str(hl), *map(str, args)], capture_output=True, text=True, timeout=TIMEOUT,
                          env=dict(os.environ, HF_HUB_OFFLINE="1"))


def blender_env(home: Path) -> dict:
    """Blender with its user folders in ``home`` (the add-on installs there, not in ~/.config) and no network."""
    for sub in ("scripts", "config", "tmp"):
        (home / sub).mkdir(parents=True, exist_ok=True)
    return dict(os.environ, BLENDER_USER_SCRIPTS=str(home / "scripts"), BLENDER_USER_CONFIG=str(home / "config"),
                TMPDIR=str(home / "tmp"), TEMP=str(home / "tmp"), HF_HUB_OFFLINE="1")


@pytest.fixture(scope="session")
def addon_zip(tmp_path_factory) -> Path:
    """The zip ``hl blender-addon`` writes (the one a user installs)."""
    if BLENDER is None:
        pytest.skip("Blender is not installed (apt install blender)")
    out = tmp_path_factory.mktemp("addon") / "hl_blender.zip"
    done = hl_command("blender-addon", "-o", out)
    assert done.returncode == 0, done.stderr
    return out


def run_blender(script: str, facts: Path, *args, ui: bool = False, home: Path) -> dict:
    """Run ``script`` (in this folder) in Blender; return the facts it wrote.

    ``ui=True`` runs Blender with its window under Xvfb (modal operators need one) and with
    simulated events; otherwise headless (``-b``).
    """
    command = [BLENDER, "--factory-startup", "--python-exit-code", "1"]
    if ui:
        xvfb = shutil.which("xvfb-run")
        if xvfb is None:
            pytest.skip("xvfb-run is not installed (apt install xvfb): the modal operator needs a window")
        command = [xvfb, "-a", "-s", "-screen 0 1280x800x24", *command, "--enable-event-simulate",
                   "--window-geometry", "0", "0", "1280", "800"]
    else:
        command.append("-b")
    command += ["--python", str(HERE / script), "--", str(facts), *map(str, args)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT, env=blender_env(home))
    log = (done.stdout + done.stderr)[-6000:]
    assert done.returncode == 0 and facts.is_file(), f"Blender exited {done.returncode}:\n{log}"
    return json.loads(facts.read_text())


def fact(facts: dict, name: str) -> dict:
    """One check's facts; fail with Blender's traceback when the check crashed."""
    assert name in facts, f"check {name} did not run"
    value = facts[name]
    if isinstance(value, dict) and "crash" in value:
        pytest.fail(f"check {name} raised inside Blender:\n{value['crash']}")
    return value
