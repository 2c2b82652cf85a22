"""Missing parent folders of ``-o``: every command creates them, but only once its inputs are good.

``hl highlight -o runs/cow-hat`` on a fresh checkout (no ``runs/``), ``hl-edit
... -o a/b/out.ply``, ``hl-segment ... -o a/b/seg``, ``hl render -o``,
``hl refine -o``, ``hl batch -o``: each makes the folders it needs. A path
that cannot be made (a file in the way, a folder that refuses writes) is one
line and exit 2, and a command that stops on bad input leaves no new folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from hl.atomic import check_output_dir, make_dirs, remove_empty_dirs
from hl.cli import main as hl_main
from hl.errors import InputError

TINY = ["--clip", "hl-tiny:random", "--no-progress", "--device", "cpu", "--bank-size", "16", "--iterations", "1"]


def _edit_main(argv):
    from edits.cli import main

    return main(argv)


def _segment_main(argv):
    from segmentation.cli import main

    return main(argv)


PROGS = {"hl": hl_main, "hl-edit": _edit_main, "hl-segment": _segment_main}


def run(prog: str, argv: list, capsys) -> tuple[int, str]:
    capsys.readouterr()
    code = PROGS[prog]([str(a) for a in argv])
    return code, capsys.readouterr().err


def one_error(code: int, err: str, prog: str, *words: str) -> str:
    assert code == 2 and "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.startswith(f"{prog}: error: ")]
    assert len(lines) == 1, err
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def tree(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*"))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    sphere = trimesh.creation.icosphere(subdivisions=1)
    sphere.export(d / "ball.obj")
    z = np.asarray(sphere.vertices)[:, 2]
    np.save(d / "top.npy", (z > 0).astype(np.float32))
    np.save(d / "bottom.npy", (z <= 0).astype(np.float32))
    (d / "broken.obj").write_text("v 0 0 0\nf 1 2 3\n")  # indexes vertices that do not exist
    return d


# ----------------------------------------------------------------------------- the helpers

def test_check_creates_nothing_and_make_dirs_reports_what_it_made(tmp_path):
    target = tmp_path / "a" / "b" / "c"
    assert check_output_dir(target) == target
    assert tree(tmp_path) == []
    (tmp_path / "a").mkdir()
    assert make_dirs(target) == [tmp_path / "a" / "b", target]  # a existed: not reported
    assert target.is_dir() and make_dirs(target) == []


def test_remove_empty_dirs_keeps_folders_with_files(tmp_path):
    created = make_dirs(tmp_path / "a" / "b" / "c")
    (tmp_path / "a" / "b" / "c" / "runs" / "x").mkdir(parents=True)  # nested empty folders go too
    remove_empty_dirs(created)
    assert tree(tmp_path) == []
    created = make_dirs(tmp_path / "a" / "b" / "c")
    (tmp_path / "a" / "b" / "kept.txt").write_text("x")
    remove_empty_dirs(created)
    assert tree(tmp_path) == ["a", "a/b", "a/b/kept.txt"]


def test_paths_that_cannot_be_made(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="file: exists and is not a directory"):
        check_output_dir(tmp_path / "file" / "a" / "b")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    with pytest.raises(InputError, match="dangling: a broken symbolic link"):
        check_output_dir(tmp_path / "dangling" / "a")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        refusing = locked if not _can_create_in(locked) else Path("/proc")  # root ignores chmod, not /proc
        if not refusing.is_dir() or _can_create_in(refusing):
            pytest.skip("no folder here refuses writes")
        with pytest.raises(InputError, match=f"{refusing}: output folder is not writable"):
            check_output_dir(refusing / "a" / "b")
        with pytest.raises(InputError, match="cannot create this folder"):
            make_dirs(refusing / "a" / "b")
        assert not (refusing / "a").exists()
    finally:
        locked.chmod(0o700)


def _can_create_in(folder: Path) -> bool:
    try:
        (folder / ".probe").write_bytes(b"")
    except OSError:
        return False
    (folder / ".probe").unlink()
    return True


# ----------------------------------------------------------------------------- every command

def test_every_command_creates_the_missing_folders_of_its_output(inputs, tmp_path, capsys):
    ball, top, bottom = inputs / "ball.obj", inputs / "top.npy", inputs / "bottom.npy"
    run_dir = tmp_path / "runs" / "ball-top"
    code, err = run("hl", ["highlight", ball, "--object", "ball", "--region", "top", "-o", run_dir, *TINY], capsys)
    assert code == 0, err
    assert (run_dir / "probabilities.npy").is_file() and (run_dir / "renders" / "final.png").is_file()

    code, err = run("hl", ["render", ball, "--run", run_dir, "--views", "1", "--resolution", "32",
                           "-o", tmp_path / "pictures" / "new" / "ball.png"], capsys)
    assert code == 0, err
    assert (tmp_path / "pictures" / "new" / "ball.png").is_file()

    code, err = run("hl-edit", ["extrude", ball, "--probabilities", top, "--distance", "0.01",
                                "-o", tmp_path / "a" / "b" / "out.ply"], capsys)
    assert code == 0, err
    assert (tmp_path / "a" / "b" / "out.ply").is_file() and (tmp_path / "a" / "b" / "out.probabilities.npy").is_file()

    code, err = run("hl-segment", [ball, "--probabilities", top, bottom, "--no-render",
                                   "-o", tmp_path / "c" / "d" / "seg"], capsys)
    assert code == 0, err
    assert (tmp_path / "c" / "d" / "seg" / "labels.npy").is_file()

    code, err = run("hl", ["refine", run_dir, "--include", "0", "--guidance", "none", "--iterations", "1",
                           "--no-progress", "-o", tmp_path / "e" / "f" / "refined"], capsys)
    assert code == 0, err
    assert (tmp_path / "e" / "f" / "refined" / "probabilities.npy").is_file()


def test_batch_checks_a_missing_root_without_making_it(inputs, tmp_path, capsys):
    jobs = tmp_path / "jobs.csv"
    jobs.write_text(f"id,mesh,object,region\nball-top,{inputs / 'ball.obj'},ball,top\n")
    code, err = run("hl", ["batch", jobs, "-o", tmp_path / "x" / "y" / "batch", "--dry-run", *TINY[:2]], capsys)
    assert code == 0, err
    (tmp_path / "bad.csv").write_text(f"id,mesh,object,region\nb,{inputs / 'missing.obj'},ball,top\n")
    code, err = run("hl", ["batch", tmp_path / "bad.csv", "-o", tmp_path / "x" / "y" / "batch"], capsys)
    one_error(code, err, "hl", "missing.obj")
    (tmp_path / "file").write_text("x")
    code, err = run("hl", ["batch", jobs, "-o", tmp_path / "file" / "batch", "--dry-run"], capsys)
    one_error(code, err, "hl", "is not a directory")
    assert tree(tmp_path) == ["bad.csv", "file", "jobs.csv"]


def test_bad_input_leaves_no_new_folder(inputs, tmp_path, capsys, monkeypatch):
    ball, broken, top = inputs / "ball.obj", inputs / "broken.obj", inputs / "top.npy"
    new = tmp_path / "new" / "deeper"
    cases = [
        ("hl", ["highlight", broken, "--object", "ball", "--region", "top", "-o", new / "run", *TINY], "broken.obj"),
        ("hl", ["render", broken, "-o", new / "x.png"], "broken.obj"),
        ("hl", ["render", ball, "--probabilities", inputs / "missing.npy", "-o", new / "x.png"], "missing.npy"),
        ("hl-edit", ["extrude", broken, "--probabilities", top, "-o", new / "x.ply"], "broken.obj"),
        ("hl-edit", ["transfer", ball, "--probabilities", top, "--to", broken, "-o", new / "x.ply"], "broken.obj"),
        ("hl-segment", [broken, "--probabilities", top, top, "-o", new / "seg"], "broken.obj"),
        ("hl-segment", [ball, "--probabilities", top, inputs / "missing.npy", "-o", new / "seg"], "missing.npy"),
        ("hl", ["refine", tmp_path / "no-run", "--include", "0", "-o", new / "refined"], "no-run"),
    ]
    for prog, argv, word in cases:
        code, err = run(prog, argv, capsys)
        one_error(code, err, prog, word)
        assert tree(tmp_path) == [], (prog, argv)

    # CLIP weights that cannot be fetched are found only after the mesh loaded: still nothing is left
    from hl.clip_model import _hub_cached

    if _hub_cached("ViT-B-32", "openai"):
        pytest.skip("ViT-B-32:openai is in the local cache: these commands would run")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.delenv("HL_CLIP_CHECKPOINT", raising=False)
    offline = ["--clip", "ViT-B-32:openai", "--no-progress", "--iterations", "1"]
    for prog, argv in [("hl", ["highlight", ball, "--object", "ball", "--region", "top", "-o", new / "run"]),
                       ("hl-edit", ["extrude", ball, "--object", "ball", "--prompt", "top", "-o", new / "x.ply"]),
                       ("hl-segment", [ball, "--object", "ball", "--regions", "top", "bottom", "-o", new / "seg"])]:
        code, err = run(prog, argv + offline, capsys)
        one_error(code, err, prog, "could not fetch CLIP weights")
        assert tree(tmp_path) == [], (prog, argv)
