"""The add-on's background commands (jobs.py) and ``hl blender-addon``, without Blender.

Stand-in commands print ``hl-progress`` lines as hl's loop does (hl/loop.py's
Progress writes the real ones; tests/hl/test_loop.py checks those), so these
tests pin down the add-on's side: parsing, counting parts, stopping by SIGINT,
passing hl's one-line errors through.
"""

from __future__ import annotations

import json
import os
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import pytest

from hl.cli import main as hl_main
from tests.blender.addon_modules import load

jobs = load("jobs")

STAND_IN = textwrap.dedent("""
    import json, signal, sys, time
    stop = []
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    units, total, pause = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    print("hl: info: starting", file=sys.stderr, flush=True)
    for unit in range(units):
        for done in range(total + 1):
            record = {"done": done, "total": total, "loss": -0.1 * done, "similarity": 0.1 * done,
                      "elapsed": 0.0, "desc": "highlight"}
            print("hl-progress " + json.dumps(record), file=sys.stderr, flush=True)
            if stop:
                print(f"hl: interrupted after iteration {done}; continue with: hl highlight --resume R",
                      file=sys.stderr, flush=True)
                sys.exit(130)
            time.sleep(pause)
    if len(sys.argv) > 4:
        print("hl: error: " + sys.argv[4], file=sys.stderr, flush=True)
        sys.exit(2)
    print("R: done")
""")


@pytest.fixture
def stand_in(tmp_path):
    path = tmp_path / "stand_in.py"
    path.write_text(STAND_IN)
    return lambda *args: [sys.executable, str(path), *map(str, args)]


def test_progress_lines_are_parsed_and_parts_counted(stand_in):
    job = jobs.Job(stand_in(3, 4, 0.0), "segment", units=3)
    seen = []
    assert job.wait(lambda j: seen.append(j.fraction), interval=0.01) == 0
    assert (job.unit, job.done, job.total) == (2, 4, 4)
    assert job.fraction == 1.0 and job.similarity == pytest.approx(0.4)
    assert seen == sorted(seen)  # the share done never goes back when the next part starts
    assert list(job.output) == ["hl: info: starting", "R: done"]  # progress lines are not kept as output
    assert "iteration 4/4 (part 3 of 3), 100%" in job.status()


def test_cancel_sends_sigint_and_the_command_stops_after_its_iteration(stand_in):
    job = jobs.Job(stand_in(1, 10_000, 0.01), "highlight")
    deadline = time.monotonic() + 60
    while job.done < 3 and time.monotonic() < deadline:
        job.poll()
        time.sleep(0.01)
    job.cancel()
    assert "stopping" in job.status()
    job.wait(interval=0.01)
    assert job.returncode == jobs.EXIT_INTERRUPTED and job.interrupted
    assert 3 <= job.done < 10_000
    assert any(line.startswith("hl: interrupted after iteration") for line in job.output)


def test_the_command_goes_on_when_nobody_reads_its_output(stand_in, tmp_path):
    """Blender quitting (or crashing) leaves no pipe to break: the output goes to a log file."""
    log = tmp_path / "logs" / "run.log"
    job = jobs.Job(stand_in(1, 300, 0.0), "highlight", log=log)
    assert job.process.wait(timeout=120) == 0  # 300 progress lines, none of them read meanwhile
    text = log.read_text()
    assert text.count("hl-progress ") == 301 and text.endswith("R: done\n")
    assert job.poll() and job.done == 300 and job.log == str(log)


def test_hls_one_line_error_is_passed_through(stand_in):
    job = jobs.Job(stand_in(1, 1, 0.0, "could not fetch CLIP weights 'ViT-B-32:openai' (offline)"), "highlight")
    assert job.wait(interval=0.01) == 2 and not job.interrupted
    assert job.error_message() == "hl: error: could not fetch CLIP weights 'ViT-B-32:openai' (offline)"


def test_a_crash_is_summed_up_in_one_line(tmp_path):
    job = jobs.Job([sys.executable, "-c", "raise SystemExit('something broke')"], "highlight")
    job.wait(interval=0.01)
    message = job.error_message()
    assert "\n" not in message and "exit status 1" in message and "something broke" in message
    assert message.endswith(f"its output is in {job.log}")


def test_blenders_python_variables_do_not_reach_hl(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", "/usr/share/blender/scripts/modules")
    monkeypatch.setenv("PYTHONHOME", "/usr")
    code = "import os; print(os.environ.get('PYTHONPATH'), os.environ.get('PYTHONHOME'))"
    job = jobs.Job([sys.executable, "-c", code], "x")
    job.wait(interval=0.01)
    assert list(job.output) == ["None None"]


def test_executables_are_found_or_reported(tmp_path):
    with pytest.raises(jobs.UserError, match="hl not found at .*nowhere/hl; set its path in Edit > Preferences"):
        jobs.find_executable(str(tmp_path / "nowhere" / "hl"))
    with pytest.raises(jobs.UserError, match="no path set"):
        jobs.find_executable("  ")
    with pytest.raises(jobs.UserError, match="not found on PATH"):
        jobs.find_executable("hl-no-such-command-here")
    hl = tmp_path / "bin" / "hl"
    hl.parent.mkdir()
    hl.write_text("#!/bin/sh\n")
    with pytest.raises(jobs.UserError, match="not found at"):  # not executable
        jobs.find_executable(str(hl))
    hl.chmod(0o755)
    (tmp_path / "bin" / "hl-segment").write_text("#!/bin/sh\n")
    (tmp_path / "bin" / "hl-segment").chmod(0o755)
    assert jobs.find_executable(str(hl)) == str(hl)
    assert jobs.sibling_executable(str(hl), "hl-segment") == str(tmp_path / "bin" / "hl-segment")
    with pytest.raises(jobs.UserError):
        jobs.Job([str(tmp_path / "missing")], "x")


def test_blender_addon_writes_the_zip_with_this_hl(tmp_path, capsys):
    out = tmp_path / "sub" / "hl_blender.zip"
    assert hl_main(["blender-addon", "-o", str(out)]) == 0
    with zipfile.ZipFile(out) as z:
        names = set(z.namelist())
        defaults = json.loads(z.read("hl_blender/defaults.json"))
        init = z.read("hl_blender/__init__.py").decode()
        manifest = z.read("hl_blender/blender_manifest.toml").decode()
    assert {"hl_blender/__init__.py", "hl_blender/operators.py", "hl_blender/blender_manifest.toml"} <= names
    hl = Path(defaults["hl"])
    assert hl.is_absolute() and hl.is_file() and os.access(hl, os.X_OK)
    assert hl.name == "hl" and hl.parent == Path(sys.executable).parent  # this venv's hl
    assert "bl_info" in init and '"blender": (3, 4, 0)' in init
    assert 'id = "hl_blender"' in manifest and 'type = "add-on"' in manifest
    assert not any("/." in n or "__pycache__" in n for n in names)
    assert hl_main(["blender-addon", "-o", str(tmp_path / "a.tar")]) == 2
    assert hl_main(["blender-addon", "-o", str(out), "--hl", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert "hl: error: " in err and "a.tar: the add-on is a .zip file" in err and "--hl" in err
    assert hl_main(["blender-addon", "-o", str(out), "--hl", str(hl)]) == 0  # replaces its own output


def test_the_subcommand_imports_nothing_heavy():
    import subprocess

    code = "import sys, hl.blender.cli; print([m for m in ('torch', 'numpy', 'trimesh') if m in sys.modules])"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"  # hl --help builds its parser


def test_the_zip_holds_every_file_of_the_addon_folder():
    from hl.blender.cli import ADDON_FILES, addon_source

    on_disk = {p.name for p in addon_source().iterdir() if p.suffix in (".py", ".toml")}
    assert on_disk == set(ADDON_FILES)
