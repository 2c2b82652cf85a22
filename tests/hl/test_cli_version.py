"""``--version`` on every console script: the installed hl's version, exit 0."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

SCRIPTS = ("hl", "hl-edit", "hl-segment")


@pytest.mark.parametrize("script", SCRIPTS)
def test_version_prints_the_installed_version_and_exits_0(script, tmp_path):
    # The console script a user runs, from the environment's bin folder, in an empty folder.
    program = Path(sys.executable).with_name(script)
    done = subprocess.run([str(program), "--version"], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert done.returncode == 0, done.stderr
    # pyproject.toml's version, as pip recorded it, not hl.__version__ (what the scripts print).
    assert done.stdout == f"{script} {version('hl')}\n"
    assert done.stderr == ""
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("script", SCRIPTS)
def test_help_lists_version(script):
    program = Path(sys.executable).with_name(script)
    done = subprocess.run([str(program), "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "--version" in done.stdout
