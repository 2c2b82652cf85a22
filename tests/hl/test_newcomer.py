"""The README's commands, read out of README.md and run verbatim from an empty folder.

A newcomer copies the commands of the main sections (set up, highlight,
render, edit, segment) into a fresh folder without network. This test does
the same, so it follows the README as it changes:

* commands that need CLIP weights (``hl highlight``, ``--object`` with
  ``--prompt`` / ``--regions``) must stop with the one-line "could not fetch
  CLIP weights" error, exit 2, and leave nothing behind (not a folder error);
* every other command must exit 0 and write its ``-o``. Files a command
  expects from the user (``camel.obj``, ``head.npy``, ``--run runs/r``) are
  made first as small stand-ins; a stand-in run is fitted with
  ``TargetGuidance``, as the README's CLIP-free example does;
* the examples named in those sections run as scripts and must exit 0.

Sections are chosen by title (``SECTIONS``), so a new section (hl batch,
hl view, hl refine, ...) is not picked up by accident; ``hl-edit`` runs the
operations of ``EDIT_OPS`` (style and compose need stylized inputs and have
their own tests in tests/edits/). Optional parts ``[...]`` and ellipses
``...`` are dropped; ``pip install`` and ``pytest`` are not run (they made
this environment), the console scripts they install are checked instead.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest
import trimesh

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
#: Title starts of the README sections whose commands run ("" is the text before the first section).
SECTIONS = ("", "Set up", "Highlight a region", "Edit the region", "Segment into parts")
#: hl-edit operations run here (the README's geometry edits).
EDIT_OPS = {"extrude", "stretch", "delete", "select", "subdivide", "remesh", "decimate", "transfer"}
PROGRAMS = {"hl": "hl.cli:main", "hl-edit": "edits.cli:main", "hl-segment": "segmentation.cli:main"}
NOT_RUN = ("pip", "pytest")
MESH_SUFFIXES = (".obj", ".off", ".ply", ".stl", ".glb")
OUTPUT_FLAGS = ("-o", "--output", "--out")
CLIP_ERROR = "could not fetch CLIP weights"


# ----------------------------------------------------------------------------- reading the README

def readme_sections(text: str) -> dict[str, str]:
    """Section title -> its text (``##`` headings; the intro is under "")."""
    parts = re.split(r"^## +(.+)$", text, flags=re.M)
    return {"": parts[0], **{parts[i].strip(): parts[i + 1] for i in range(1, len(parts), 2)}}


def shell_lines(section: str) -> list[str]:
    """The commands of a section: its ``bash`` blocks split at ``&&``, and inline ``python examples/...``."""
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", section, flags=re.S):
        for line in block.splitlines():
            line = re.sub(r"\s+#.*$", "", line).strip()  # a trailing comment
            line = re.sub(r"\s+\[[^\]]*\]", "", line)  # optional parts: [--jobs 2] (not ".[dev]")
            line = re.sub(r"\s+\.\.\.(?=\s|$)", "", line)  # ellipses: --runs a b ...
            lines += [part.strip() for part in line.split("&&") if part.strip()]
    lines += re.findall(r"`(python examples/[^`]+)`", section)
    return lines


def selected_commands(text: str) -> list[list[str]]:
    sections = readme_sections(text)
    commands = []
    for start in SECTIONS:
        titles = [t for t in sections if (t.startswith(start) if start else t == "")]
        assert titles, f"README.md has no section starting with {start!r}: update SECTIONS in {__file__}"
        for line in shell_lines(sections[titles[0]]):
            argv = shlex.split(line)
            if argv[0] == "hl-edit" and argv[1] not in EDIT_OPS:
                continue
            commands.append(argv)
    return commands


def test_the_readme_has_the_commands_this_test_runs():
    commands = selected_commands(README.read_text(encoding="utf-8"))
    programs = [c[0] if c[0] != "python" else c[1] for c in commands]
    assert ["hl", "highlight", "--example", "cow", "--object", "cow", "--region", "hat", "-o",
            "runs/cow-hat"] in commands
    assert programs.count("hl") >= 3 and programs.count("hl-edit") >= 4 and programs.count("hl-segment") >= 3
    assert "examples/target_guidance_cow.py" in programs
    assert set(programs) <= {*PROGRAMS, *NOT_RUN, "python"} | {p for p in programs if p.startswith("examples/")}
    assert not any(a.startswith("[") or a == "..." for c in commands for a in c)


def test_set_up_installs_the_commands_the_readme_uses():
    scripts = {e.name: e.value for e in entry_points(group="console_scripts")}
    for name, target in PROGRAMS.items():
        assert scripts.get(name) == target, f"{name} is not installed (pip install -e '.[dev]')"


# ----------------------------------------------------------------------------- stand-ins

def _needs_clip(argv: list[str]) -> bool:
    return argv[:2] == ["hl", "highlight"] or ("--object" in argv and ("--prompt" in argv or "--regions" in argv))


def _values(argv: list[str], flag: str) -> list[str]:
    """The values after ``flag`` (up to the next option or ``then``)."""
    if flag not in argv:
        return []
    out = []
    for arg in argv[argv.index(flag) + 1:]:
        if arg.startswith("-") or arg == "then":
            break
        out.append(arg)
    return out


def _outputs(argv: list[str]) -> list[str]:
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a in OUTPUT_FLAGS]


def _input_mesh(argv: list[str]) -> Path | None:
    """The command's input mesh: ``--example NAME`` or its first mesh-file argument that is not an output."""
    if "--example" in argv:
        import pymeshlab

        return Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / f"{_values(argv, '--example')[0]}.obj"
    outputs = set(_outputs(argv))
    for arg in argv[1:]:
        if Path(arg).suffix.lower() in MESH_SUFFIXES and arg not in outputs:
            return Path(arg)
    return None


def _make_stand_ins(argv: list[str], made: list[str]) -> None:
    """Create what the command reads from the user and is not there (see module docstring)."""
    mesh_path = _input_mesh(argv)
    if mesh_path is not None and not mesh_path.exists():
        trimesh.creation.icosphere(subdivisions=2).export(mesh_path)
        made.append(str(mesh_path))
    if mesh_path is None:
        return
    import hl

    mesh = hl.load_mesh(mesh_path)
    up = mesh.V[:, 1] > np.median(mesh.V[:, 1])
    for k, path in enumerate(_values(argv, "--probabilities")):
        if not Path(path).exists():
            np.save(path, (up if k % 2 == 0 else ~up).astype(np.float32))
            made.append(path)
    for k, run_dir in enumerate(_values(argv, "--run") + _values(argv, "--runs")):
        if not Path(run_dir).exists():
            config = hl.preset("paper")
            config.optim.iterations, config.views.bank_size, config.device = 2, 16, "cpu"
            config.object, config.region = "object", Path(run_dir).name  # hl-segment --runs names classes by it
            target = (up if k % 2 == 0 else ~up).astype(np.float32)
            hl.highlight(mesh, config=config, guidance=hl.TargetGuidance(target), run_dir=run_dir, progress=False)
            made.append(run_dir)


# ----------------------------------------------------------------------------- running them

def _tree(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")}


def _run(argv: list[str], capsys) -> tuple[int, str]:
    """Run an ``hl``/``hl-edit``/``hl-segment`` command line through its console-script function."""
    from importlib import import_module

    module, function = PROGRAMS[argv[0]].split(":")
    capsys.readouterr()
    code = getattr(import_module(module), function)(argv[1:])
    return code, capsys.readouterr().err


def test_readme_commands_from_an_empty_folder(tmp_path, monkeypatch, capsys):
    from hl.clip_model import _hub_cached

    if _hub_cached("ViT-B-32", "openai") or _hub_cached("ViT-L-14", "openai"):
        pytest.skip("CLIP weights are in the local cache: the highlight commands would run for minutes")
    folder = tmp_path / "newcomer"
    folder.mkdir()
    monkeypatch.chdir(folder)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.delenv("HL_CLIP_CHECKPOINT", raising=False)
    examples = []
    ran = {"clip error": 0, "ran": 0}
    for argv in selected_commands(README.read_text(encoding="utf-8")):
        if argv[0] in NOT_RUN:
            continue
        if argv[0] == "python":
            examples.append(argv)
            continue
        made: list[str] = []
        _make_stand_ins(argv, made)
        before = _tree(folder)
        code, err = _run(argv, capsys)
        line = shlex.join(argv)
        assert "Traceback" not in err, f"{line}\n{err}"
        if _needs_clip(argv):
            errors = [e for e in err.splitlines() if e.startswith(f"{argv[0]}: error: ")]
            assert code == 2 and len(errors) == 1 and CLIP_ERROR in errors[0], f"{line}\n{err}"
            assert _tree(folder) == before, f"{line} left {sorted(_tree(folder) - before)}"
            ran["clip error"] += 1
        else:
            assert code == 0, f"{line} (stand-ins: {made})\n{err}"
            for out in _outputs(argv):
                path = Path(out)
                assert path.is_file() or (path.is_dir() and any(path.iterdir())), f"{line}: no {out}"
            ran["ran"] += 1
    assert ran["clip error"] >= 3 and ran["ran"] >= 6, ran
    assert Path("renders/cow.png").is_file()  # hl render made renders/ itself

    # the examples: scripts of the checkout, run here; docs/images/ is a folder every checkout has
    (folder / "docs" / "images").mkdir(parents=True)
    (folder / "examples").symlink_to(REPO / "examples")
    env = dict(os.environ, HF_HUB_OFFLINE="1", MPLBACKEND="Agg")
    for argv in examples:
        before = _tree(folder)
        done = subprocess.run([sys.executable, *argv[1:]], cwd=folder, env=env, capture_output=True, text=True,
                              timeout=600)
        assert done.returncode == 0, f"{shlex.join(argv)}\n{done.stderr[-3000:]}"
        assert _tree(folder) - before, f"{shlex.join(argv)} wrote nothing"
