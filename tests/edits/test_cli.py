"""hl-edit: parsing, region sources, outputs and sidecars, chaining, mistakes."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import edits
from edits.cli import main
from tests.edits.conftest import make_field

BUILTINS = ("extrude", "stretch", "delete", "select", "subdivide", "remesh", "decimate", "transfer")
HL_EDIT = Path(sys.executable).parent / "hl-edit"


@pytest.fixture
def work(tmp_path, bumpy, monkeypatch):
    """tmp folder with in.obj, p.npy (z > 0.4), and a run directory r/ (with a field)."""
    from hl.field import HighlightField
    from hl.highlighted_mesh import write_mesh
    from hl.probabilities import save_probabilities

    monkeypatch.chdir(tmp_path)
    V, F = bumpy
    write_mesh(tmp_path / "in.obj", V, F)
    np.save(tmp_path / "p.npy", (V[:, 2] > 0.4).astype(np.float32))
    run = tmp_path / "r"
    run.mkdir()
    field = make_field(V, seed=5)
    write_mesh(run / "highlight.ply", V, F, vertex_attributes={"highlight": field.query(V)})
    save_probabilities(run / "probabilities.npy", field.query(V))
    field.save(run)
    assert isinstance(HighlightField.load(run), HighlightField)
    return tmp_path


def _load(path):
    from hl.highlighted_mesh import HighlightedMesh

    return HighlightedMesh.load(path)


def _error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith("hl-edit: error: ")
    return err[-1]


def test_list_shows_every_builtin_with_a_summary(capsys):
    assert main(["--list"]) == 0
    lines = dict(line.split(None, 1) for line in capsys.readouterr().out.strip().splitlines())
    for name in BUILTINS:
        assert name in lines and len(lines[name].strip()) > 10
    for name, entry in edits.discover().items():
        assert lines[name].strip() == entry.plugin.summary


@pytest.mark.parametrize("op, options", [("extrude", ["--distance", "--soft", "--absolute", "--threshold"]),
                                         ("stretch", ["--offset", "--soft", "--absolute"]),
                                         ("delete", ["--threshold"]), ("select", ["--threshold"]),
                                         ("subdivide", ["--levels", "--method"]),
                                         ("remesh", ["--edge-length", "--absolute"]),
                                         ("decimate", ["--faces"]), ("transfer", ["--to"])])
def test_op_help_documents_its_options(capsys, op, options):
    with pytest.raises(SystemExit) as exit_:
        main([op, "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: hl-edit {op}")
    for option in options + ["--run", "--from", "--probabilities", "--object", "--prompt", "--clip", "-o"]:
        assert option in out


def test_cli_matches_python_and_writes_sidecars(work):
    from edits import extrude
    from hl.highlighted_mesh import HighlightedMesh

    assert main(["extrude", "in.obj", "--probabilities", "p.npy", "--distance", "0.03", "-o", "out.ply"]) == 0
    out = _load("out.ply")
    expected = extrude(HighlightedMesh.load("in.obj", probabilities="p.npy"), 0.03)
    np.testing.assert_allclose(out.V, expected.V, atol=1e-6)  # PLY stores float32
    np.testing.assert_array_equal(out.F, expected.F)
    np.testing.assert_array_equal(np.load("out.probabilities.npy"), expected.p)
    assert not Path("out.field").exists()


def test_ply_carries_p_as_the_highlight_property(work):
    import trimesh

    assert main(["subdivide", "--run", "r", "--method", "midpoint", "-o", "sub.ply"]) == 0
    raw = trimesh.load("sub.ply", process=False).metadata["_ply_raw"]["vertex"]["data"]
    np.testing.assert_array_equal(raw["highlight"], np.load("sub.probabilities.npy"))


def test_documented_shell_chain(work):
    """hl-edit subdivide in.obj --run r -o a.ply && hl-edit extrude a.ply --from a.ply -o b.ply"""
    from edits import extrude

    if not HL_EDIT.exists():
        pytest.skip("hl-edit console script not installed beside this python")
    cmd = f"'{HL_EDIT}' subdivide in.obj --run r -o a.ply && '{HL_EDIT}' extrude a.ply --from a.ply -o b.ply"
    done = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, cwd=work)
    assert done.returncode == 0, done.stderr
    assert "from the saved field" in done.stderr  # says which way p was made
    a, b = _load("a.ply"), _load("b.ply")
    assert Path("a.field/field.json").is_file() and a.field is not None
    n = 642  # input vertices keep their p (Loop moved them); new vertices get the field's value
    np.testing.assert_array_equal(a.p[:n], np.load("r/probabilities.npy"))
    np.testing.assert_allclose(a.p[n:], a.field.query(a.V[n:]), atol=1e-5)
    assert not Path("b.field").exists()  # extrude moved vertices: the field no longer fits
    np.testing.assert_array_equal(b.p, a.p)
    np.testing.assert_allclose(b.V, extrude(a, 0.02).V, atol=1e-6)


def test_then_and_pipeline_file_apply_steps_in_order(work):
    from edits import select, stretch, subdivide
    from hl.highlighted_mesh import HighlightedMesh

    argv = ["subdivide", "in.obj", "--probabilities", "p.npy", "--levels", "1", "--method", "midpoint",
            "then", "stretch", "--offset", "0", "0", "0.1", "--soft", "then", "select", "-o", "t.off"]
    assert main(argv) == 0
    Path("steps.txt").write_text("# two steps\nsubdivide --levels 1 --method midpoint\n\n"
                                 "stretch --offset 0 0 0.1 --soft   # soft\nselect\n")
    assert main(["--pipeline", "steps.txt", "in.obj", "--probabilities", "p.npy", "-o", "f.off"]) == 0
    expected = select(stretch(subdivide(HighlightedMesh.load("in.obj", probabilities="p.npy"), 1, "midpoint"),
                              (0, 0, 0.1), soft=True))
    for name in ("t.off", "f.off"):
        got = _load(name)
        np.testing.assert_allclose(got.V, expected.V, atol=1e-9)
        np.testing.assert_array_equal(got.F, expected.F)
        np.testing.assert_array_equal(got.p, expected.p)


@pytest.mark.parametrize("fmt", ["ply", "obj", "off", "glb", "stl"])
def test_every_output_format_reloads_with_p_aligned(work, fmt):
    assert main(["delete", "in.obj", "--probabilities", "p.npy", "-o", f"d.{fmt}"]) == 0
    assert main(["select", f"d.{fmt}", "--from", f"d.{fmt}", "--threshold", "0.0", "-o", f"e.{fmt}"]) == 0
    d, e = _load(f"d.{fmt}"), _load(f"e.{fmt}")
    assert len(d.p) == len(d.V) and np.all(d.p == 0)  # delete left only outside vertices
    np.testing.assert_allclose(e.V, d.V, atol=1e-6)
    if fmt == "stl":  # one vertex per face corner, so p follows the corners
        assert len(d.V) == 3 * len(d.F)


def test_field_rides_along_and_is_used_in_the_next_call(work, capsys):
    assert main(["transfer", "--run", "r", "--to", "in.obj", "-o", "t.ply"]) == 0
    assert main(["remesh", "t.ply", "--from", "t.ply", "--edge-length", "0.05", "-o", "m.ply"]) == 0
    err = capsys.readouterr().err
    assert err.count("from the saved field") == 2
    m = _load("m.ply")
    np.testing.assert_allclose(m.p, m.field.query(m.V), atol=1e-6)


def test_mesh_with_a_run_replaces_the_geometry_keeps_the_field(work):
    assert main(["select", "in.obj", "--run", "r", "-o", "s.obj"]) == 0
    s = _load("s.obj")
    assert s.field is not None and np.all(s.p >= 0.5)


@pytest.mark.parametrize("argv, message", [
    (["extrude", "in.obj", "-o", "x.ply"], "no region given"),
    (["extrude", "in.obj", "--probabilities", "p.npy", "--run", "r", "-o", "x.ply"], "exactly one region source"),
    (["extrude", "in.obj", "--object", "cow", "-o", "x.ply"], "--object and --prompt go together"),
    (["extrud", "in.obj", "--probabilities", "p.npy", "-o", "x.ply"], "did you mean 'extrude'"),
    (["stretch", "in.obj", "--probabilities", "p.npy", "--offset", "1", "2", "-o", "x.ply"], "--offset"),
    (["stretch", "in.obj", "--probabilities", "p.npy", "--offset", "1", "x", "2", "-o", "x.ply"], "--offset"),
    (["extrude", "in.obj", "--probabilities", "p.npy"], "no output given"),
    (["extrude", "in.obj", "--probabilities", "p.npy", "-o", "in.obj"], "would overwrite an input"),
    (["extrude", "in.obj", "--run", "r", "-o", "r/highlight.ply"], "would overwrite an input"),
    (["transfer", "--run", "r", "--to", "in.obj", "-o", "in.obj"], "would overwrite an input"),
    (["extrude", "in.obj", "--probabilities", "p.npy", "-o", "x.xyz"], "unsupported output format"),
    (["extrude", "in.obj", "--probabilities", "p.npy", "--iterations", "3", "-o", "x.ply"],
     "only apply with --object"),
    (["extrude", "in.obj", "--probabilities", "p.npy", "then", "-o", "x.ply"], "followed by an operation"),
    (["extrude", "in.obj", "--probabilities", "p.npy", "then"], "empty step"),
    (["extrude", "in.obj", "--probabilities", "p.npy", "then", "select", "other.obj", "-o", "x.ply"],
     "given twice"),
    (["--pipeline", "missing.txt", "in.obj", "--probabilities", "p.npy", "-o", "x.ply"], "no such file"),
    (["-o", "x.ply"], "no operation given"),
    ([], "no operation given"),
    (["subdivide", "in.obj", "--probabilities", "p.npy", "--levels", "0", "-o", "x.ply"], "at least 1"),
    (["decimate", "in.obj", "--probabilities", "p.npy", "-o", "x.ply"], "--faces"),
    (["transfer", "in.obj", "--probabilities", "p.npy", "--to", "nowhere.obj", "-o", "x.ply"], "no such file"),
    (["extrude", "--probabilities", "p.npy", "-o", "x.ply"], "needs an input MESH"),
    (["extrude", "--run", "nowhere", "-o", "x.ply"], "no such run directory"),
])
def test_mistakes_are_one_line_errors(work, capsys, argv, message):
    assert message in _error(capsys, argv)


def test_sidecar_of_an_input_is_not_overwritten(work, capsys):
    assert main(["subdivide", "--run", "r", "-o", "a.obj"]) == 0
    before = Path("a.probabilities.npy").read_bytes()
    assert "would overwrite an input" in _error(capsys, ["select", "a.obj", "--from", "a.obj", "-o", "a.ply"])
    assert Path("a.probabilities.npy").read_bytes() == before


def test_region_riding_with_the_mesh_is_hinted(work, capsys):
    assert main(["select", "in.obj", "--probabilities", "p.npy", "-o", "s.ply"]) == 0
    assert "add --from s.ply" in _error(capsys, ["delete", "s.ply", "-o", "x.ply"])


def test_object_prompt_runs_the_highlighter_with_its_options(work, monkeypatch, capsys):
    """Wiring only (fast): the real optimisation is exercised in test_highlighter_end_to_end."""
    import hl
    import hl.highlighter
    from hl.highlighted_mesh import HighlightedMesh

    seen = {}

    def fake_highlight(mesh, object=None, region=None, config=None, run_dir=None, progress=True, **kw):
        seen.update(object=object, region=region, iterations=config.optim.iterations, clip=config.clip,
                    seed=config.optim.seed, n=mesh.n_vertices, run_dir=run_dir)
        field = make_field(mesh.V)
        return hl.highlighter.Highlight(HighlightedMesh(mesh.V, mesh.F, field.query(mesh.V), field), config)

    monkeypatch.setattr(hl.highlighter, "highlight", fake_highlight)
    argv = ["extrude", "in.obj", "--object", "camel", "--prompt", "shinguards", "--distance", "0.02",
            "--clip", "hl-tiny:random", "--iterations", "7", "--seed", "3", "-o", "camel.ply"]
    assert main(argv) == 0
    assert seen == dict(object="camel", region="shinguards", iterations=7, clip="hl-tiny:random", seed=3,
                        n=642, run_dir=None)
    assert Path("camel.probabilities.npy").is_file()


@pytest.mark.slow
def test_highlighter_end_to_end(work):
    """--object/--prompt with the tiny random CLIP, then reuse of the saved run without re-optimising."""
    if not HL_EDIT.exists():
        pytest.skip("hl-edit console script not installed beside this python")
    first = subprocess.run([str(HL_EDIT), "subdivide", "in.obj", "--object", "ball", "--prompt", "top",
                            "--clip", "hl-tiny:random", "--iterations", "2", "--no-progress",
                            "--method", "midpoint", "--save-run", "run2", "-o", "a.ply"],
                           capture_output=True, text=True, cwd=work)
    assert first.returncode == 0, first.stderr
    second = subprocess.run([str(HL_EDIT), "subdivide", "in.obj", "--run", "run2", "--method", "midpoint",
                             "-o", "b.ply"], capture_output=True, text=True, cwd=work)
    assert second.returncode == 0, second.stderr
    assert "highlighting" not in second.stderr
    a, b = _load(work / "a.ply"), _load(work / "b.ply")
    np.testing.assert_allclose(a.p, b.p, atol=1e-6)
    np.testing.assert_allclose(a.p, a.field.query(a.V), atol=1e-5)
