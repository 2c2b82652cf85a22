"""hl refine's bad input: one ``hl: error:`` line, exit 2, nothing written, the source untouched."""

import numpy as np
import pytest
import trimesh

import hl
from hl.cli import main as hl_main
from hl.guidance import TargetGuidance


def tree(folder):
    return {p.relative_to(folder).as_posix(): (p.read_bytes() if p.is_file() else None)
            for p in sorted(folder.rglob("*"))}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A finished run on an icosphere (642 vertices), 5 TargetGuidance iterations."""
    m = trimesh.creation.icosphere(subdivisions=3)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    config = hl.preset("paper", object="ball", region="top")
    config.optim.iterations = 5
    config.views.bank_size = 16
    config.views.primary_view = (0.0, 0.0)
    config.render.resolution = 32
    folder = tmp_path_factory.mktemp("bad") / "run"
    hl.highlight((V, F), config=config, guidance=TargetGuidance(V[:, 1] > 0.5), run_dir=folder, progress=False)
    return folder


CASES = {
    "id out of range": (["--include", "642"], "vertex id 642 is out of range (the mesh has 642 vertices"),
    "negative id": (["--exclude", "-3"], "vertex id -3 is out of range"),
    "not a number": (["--include", "1,two"], "--include '1,two': expected vertex ids separated by commas"),
    "a float id": (["--exclude", "1.5"], "--exclude '1.5': expected vertex ids"),
    "two coordinates": (["--include-points", "0,1"], "--include-points '0,1': expected points as X,Y,Z"),
    "not a point": (["--exclude-points", "0,1,x"], "expected points as X,Y,Z"),
    "nan point": (["--include-points", "nan,0,0"], "expected points as X,Y,Z"),
    "point off the mesh": (["--include-points", "5,5,5"], "point 5,5,5 is"),
    "in and out": (["--include", "4,5", "--exclude", "5"], "vertex 5 is marked both in (include) and out"),
    "no clicks": ([], "nothing to refine"),
    "negative iterations": (["--include", "1", "--iterations", "-1"], "iterations must be an integer >= 0"),
    "no iterations at all": (["--include", "1", "--iterations", "0", "--click-iterations", "0"],
                             "iterations and click iterations are both 0"),
    "negative reach": (["--include", "1", "--reach", "-1"], "reach must lie in [0, 1]"),
}


def run(argv, capsys):
    capsys.readouterr()
    code = hl_main([str(a) for a in argv])
    return code, capsys.readouterr().err


def check_one_line(code, err, expected):
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("hl: error: "), err
    assert expected in lines[0], err
    assert "Traceback" not in err


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_clicks(case, run_dir, tmp_path, capsys):
    argv, expected = CASES[case]
    before = tree(run_dir)
    out = tmp_path / "new"
    code, err = run(["refine", run_dir, *argv, "-o", out], capsys)
    check_one_line(code, err, expected)
    assert not out.exists() and tree(run_dir) == before


def test_paths_that_are_not_runs(run_dir, tmp_path, capsys):
    mesh = tmp_path / "ball.obj"
    trimesh.creation.icosphere(subdivisions=1).export(mesh)
    for path, expected in [(tmp_path / "missing", "no such run directory"), (mesh, "is a file, not a run directory"),
                           (tmp_path, "not a finished highlight run (no probabilities.npy)")]:
        code, err = run(["refine", path, "--include", "1", "-o", tmp_path / "out"], capsys)
        check_one_line(code, err, expected)
    assert not (tmp_path / "out").exists()


def test_outputs_that_would_touch_the_source_or_another_run(run_dir, tmp_path, capsys):
    before = tree(run_dir)
    for out in (run_dir, run_dir / "inside"):
        code, err = run(["refine", run_dir, "--include", "1", "-o", out, "--overwrite"], capsys)
        check_one_line(code, err, "choose one outside the source run")
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "notes.txt").write_text("mine")
    code, err = run(["refine", run_dir, "--include", "1", "-o", taken], capsys)
    check_one_line(code, err, "run directory is not empty")
    assert tree(run_dir) == before and (taken / "notes.txt").read_text() == "mine"


def test_python_api_bad_input_raises_input_error(run_dir):
    with pytest.raises(hl.InputError, match="unknown option"):
        hl.refine(run_dir, include=[1], radius_m=3)
    with pytest.raises(hl.InputError, match="unknown guidance"):
        hl.refine(run_dir, include=[1], guidance="clip")
    with pytest.raises(hl.InputError, match="source must be a run directory or an hl.Highlight"):
        hl.refine(42, include=[1])
    with pytest.raises(hl.InputError, match="expected a flat list"):
        hl.refine(run_dir, include=[[1, 2], [3]])
