"""hl-edit style / compose: files in, files out; the input's own look; chaining; mistakes (exit 2, nothing written)."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from edits import Look
from edits.cli import main
from edits.styled import StyledMesh, load_styled
from hl.highlighted_mesh import GRAY, HighlightedMesh
from tests.edits.conftest import area_weighted_normals, make_field
from tests.edits.styled_meshes import noise_texture, torus


@pytest.fixture
def work(tmp_path, bumpy, monkeypatch):
    """in.obj (plain), top.npy / bottom.npy (regions), brick.ply and moss.glb (same-vertex styles), run r/."""
    from hl.highlighted_mesh import write_mesh
    from hl.probabilities import save_probabilities

    monkeypatch.chdir(tmp_path)
    V, F = bumpy
    write_mesh("in.obj", V, F)
    np.save("top.npy", (V[:, 2] > 0.4).astype(np.float32))
    np.save("bottom.npy", (V[:, 2] < -0.4).astype(np.float32))
    N = area_weighted_normals(V, F)
    rng = np.random.default_rng(0)
    StyledMesh(V - 0.01 * N, F, Look(vertex_colors=np.round(rng.random((len(V), 3)) * 255) / 255)).save("brick.ply")
    StyledMesh(V + 0.01 * N, F, Look(vertex_colors=np.tile([0.2, 0.6, 0.1], (len(V), 1)))).save("moss.glb")
    Path("r").mkdir()
    field = make_field(V, seed=5)
    write_mesh("r/highlight.ply", V, F, vertex_attributes={"highlight": field.query(V)})
    save_probabilities("r/probabilities.npy", field.query(V))
    field.save("r")
    return tmp_path


def _error(capsys, argv):
    before = sorted(str(p) for p in Path(".").rglob("*"))
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith("hl-edit: error: ")
    assert sorted(str(p) for p in Path(".").rglob("*")) == before          # nothing written
    return err[-1]


def _rgb(path):
    import trimesh

    return np.asarray(trimesh.load(path, process=False, force="mesh").visual.vertex_colors)[:, :3]


@pytest.mark.parametrize("ext", ["ply", "obj", "glb"])
def test_style_from_the_shell_matches_python(work, ext, capsys):
    from edits import style

    assert main(["style", "in.obj", "--style", "brick.ply", "--probabilities", "top.npy", "-o", f"out.{ext}"]) == 0
    assert "brick.ply has the input's vertices and faces (same order)" in capsys.readouterr().err
    expected = style(HighlightedMesh.load("in.obj", probabilities="top.npy"), "brick.ply")
    np.testing.assert_array_equal(_rgb(f"out.{ext}"), np.round(expected.look.vertex_colors * 255))
    again = HighlightedMesh.load(f"out.{ext}")
    np.testing.assert_allclose(again.V, expected.V, atol=1e-6)
    np.testing.assert_array_equal(again.p, np.load("top.npy"))


def test_the_inputs_own_texture_is_the_base_and_the_output_is_textured(work, capsys):
    """MESH is a textured OBJ: outside the region its texels stay; a vertex-coloured style goes in."""
    from PIL import Image

    V, F, uv, T = torus(24, 12)
    base = StyledMesh(V, F, Look(texture=noise_texture(64, 1), uv=uv, uv_faces=T))
    base.save("donut.obj")
    StyledMesh(V, F, Look(vertex_colors=np.tile([1.0, 0.0, 0.0], (len(V), 1)))).save("red.ply")
    np.save("none.npy", np.zeros(len(V), np.float32))
    assert main(["style", "donut.obj", "--style", "red.ply", "--probabilities", "none.npy", "-o", "o.obj"]) == 0
    assert "base: a 64×64 texture (donut.obj)" in capsys.readouterr().err
    np.testing.assert_array_equal(np.asarray(Image.open("o.png")), base.look.texture)
    np.save("all.npy", np.ones(len(V), np.float32))
    assert main(["style", "donut.obj", "--style", "red.ply", "--probabilities", "all.npy", "-o", "a.glb"]) == 0
    back = load_styled("a.glb")
    assert back.look.kind == "texture"
    covered = np.any(back.look.texture != np.asarray(Image.open("o.png")), axis=2)
    assert covered.mean() > 0.5 and np.all(back.look.texture[covered] == [255, 0, 0])


def test_compose_from_the_shell_with_probabilities_runs_and_labels(work):
    V = load_styled("in.obj").V
    F = load_styled("in.obj").F
    assert main(["compose", "in.obj", "--styles", "brick.ply", "moss.glb", "--probabilities", "top.npy",
                 "bottom.npy", "-o", "p.ply"]) == 0
    rgb = _rgb("p.ply")
    top, bottom = np.load("top.npy") == 1, np.load("bottom.npy") == 1
    np.testing.assert_array_equal(rgb[top], _rgb("brick.ply")[top])
    assert np.all(rgb[bottom] == [51, 153, 26]) and np.all(rgb[~(top | bottom)] == np.round(GRAY * 255))
    assert main(["compose", "in.obj", "--styles", "moss.glb", "--runs", "r", "-o", "q.ply"]) == 0
    assert np.all(_rgb("q.ply")[np.load("r/probabilities.npy") >= 0.5] == [51, 153, 26])
    labels = (V[F].mean(axis=1)[:, 2] > 0).astype(np.int64)
    Path("seg").mkdir()
    np.save("seg/labels.npy", labels)
    Path("seg/labels.json").write_text(json.dumps({"format": "hl.segmentation", "n_faces": len(F),
                                                   "n_vertices": len(V), "labels": {"0": "low", "1": "high"}}))
    assert main(["compose", "in.obj", "--styles", "moss.glb", "brick.ply", "--labels", "seg", "-o", "l.glb"]) == 0
    lab = HighlightedMesh.load("l.glb")
    assert len(lab.V) > len(V)                                   # boundary vertices written once per label
    corner = _rgb("l.glb")[lab.F]
    assert np.all(corner[labels == 0] == [51, 153, 26])


def test_style_then_other_edits_and_a_second_style_over_the_first(work):
    import trimesh

    assert main(["style", "in.obj", "--style", "brick.ply", "--probabilities", "top.npy",
                 "then", "extrude", "--distance", "0.01", "-o", "a.ply"]) == 0
    first = _rgb("a.ply")
    top = np.load("top.npy") == 1
    np.testing.assert_array_equal(first[top], _rgb("brick.ply")[top])      # colours survived the extrude
    # a.ply (a style output) as the base of a second style: its colours stay outside the second region
    assert main(["style", "a.ply", "--from", "a.ply", "--style", "moss.glb", "--max-distance", "0.2",
                 "-o", "b.ply"]) == 0
    second = _rgb("b.ply")
    np.testing.assert_array_equal(second[~top], first[~top])
    assert np.all(second[top] == [51, 153, 26])
    assert trimesh.load("b.ply", process=False).visual.kind == "vertex"


def test_a_run_without_mesh_has_a_gray_base(work, capsys):
    assert main(["style", "--run", "r", "--style", "brick.ply", "-o", "g.ply"]) == 0
    assert "gray is the base" in capsys.readouterr().err
    p = np.load("r/probabilities.npy")
    assert np.all(_rgb("g.ply")[p < 0.5] == np.round(GRAY * 255))


def test_highlight_colours_of_an_hl_output_are_not_taken_as_the_base(work, capsys):
    assert main(["select", "in.obj", "--probabilities", "top.npy", "--threshold", "0", "-o", "h.ply"]) == 0
    assert main(["style", "h.ply", "--from", "h.ply", "--style", "brick.ply", "-o", "s.ply"]) == 0
    assert "its colours are hl's highlight colours" in capsys.readouterr().err
    assert np.all(_rgb("s.ply")[np.load("top.npy") == 0] == np.round(GRAY * 255))


def _textured_style(broken: str):
    """A textured copy of the bumpy mesh (UV = x, y) with its MTL or PNG damaged."""
    mesh = load_styled("in.obj")
    uv = (mesh.V[:, :2] - mesh.V[:, :2].min(0)) / np.ptp(mesh.V[:, :2], axis=0)
    StyledMesh(mesh.V, mesh.F, Look(texture=noise_texture(16, 1), uv=uv, uv_faces=mesh.F)).save("tex.obj")
    if broken == "texture":
        Path("tex.png").write_bytes(b"not a png")
    elif broken == "mtl":
        os.remove("tex.mtl")
    return "tex.obj"


@pytest.mark.parametrize("case, message", [
    ("other object", "not a stylization of the input mesh"),
    ("count mismatch", "it has"),
    ("texture", "cannot read the texture image"),
    ("mtl", "material library tex.mtl: no such file"),
    ("k styles", "2 styles but 1 region (--probabilities)"),
    ("k runs", "1 style but 2 regions (--runs)"),
    ("k labels", "1 style but seg has 2 classes (low, high)"),
    ("labels of another mesh", "labels of another mesh"),
    ("no regions", "compose needs exactly one region source"),
    ("two sources", "got --runs and --probabilities"),
    ("common source", "brings its own regions, so --run has no use here"),
    ("soft labels", "--soft blends probabilities"),
    ("texture overwrite", "would overwrite an input"),
    ("feather soft", "feather softens a hard boundary"),
])
def test_mistakes_are_one_line_and_write_nothing(work, capsys, case, message):
    from edits import delete
    from hl.highlighted_mesh import write_mesh

    V, F = load_styled("in.obj").V, load_styled("in.obj").F
    Path("seg").mkdir()
    np.save("seg/labels.npy", np.zeros(len(F), np.int64))
    Path("seg/labels.json").write_text(json.dumps({"n_faces": len(F), "n_vertices": len(V),
                                                   "labels": {"0": "low", "1": "high"}}))
    if case == "other object":
        write_mesh("far.ply", V + 10.0, F)
        argv = ["style", "in.obj", "--style", "far.ply", "--probabilities", "top.npy", "-o", "x.ply"]
    elif case == "count mismatch":
        part = delete(HighlightedMesh.load("in.obj", probabilities="top.npy"))
        write_mesh("part.ply", part.V, part.F)
        argv = ["style", "in.obj", "--style", "part.ply", "--probabilities", "top.npy", "-o", "x.ply"]
    elif case in ("texture", "mtl"):
        argv = ["style", "in.obj", "--style", _textured_style(case), "--probabilities", "top.npy", "-o", "x.ply"]
    elif case == "k styles":
        argv = ["compose", "in.obj", "--styles", "brick.ply", "moss.glb", "--probabilities", "top.npy", "-o", "x.ply"]
    elif case == "k runs":
        argv = ["compose", "in.obj", "--styles", "brick.ply", "--runs", "r", "r", "-o", "x.ply"]
    elif case == "k labels":
        argv = ["compose", "in.obj", "--styles", "brick.ply", "--labels", "seg", "-o", "x.ply"]
    elif case == "labels of another mesh":
        Path("seg/labels.json").write_text(json.dumps({"n_faces": 10, "n_vertices": 7, "labels": {"0": "a"}}))
        argv = ["compose", "in.obj", "--styles", "brick.ply", "--labels", "seg", "-o", "x.ply"]
    elif case == "no regions":
        argv = ["compose", "in.obj", "--styles", "brick.ply", "-o", "x.ply"]
    elif case == "two sources":
        argv = ["compose", "in.obj", "--styles", "brick.ply", "--runs", "r", "--probabilities", "top.npy",
                "-o", "x.ply"]
    elif case == "common source":
        argv = ["compose", "in.obj", "--styles", "brick.ply", "--probabilities", "top.npy",
                "then", "extrude", "--run", "r", "-o", "x.ply"]
    elif case == "soft labels":
        argv = ["compose", "in.obj", "--styles", "brick.ply", "moss.glb", "--labels", "seg", "--soft", "-o", "x.ply"]
    elif case == "texture overwrite":   # out.obj would write out.png beside it: the style's own texture
        styled = _textured_style("none")
        os.replace("tex.png", "out.png")
        Path("tex.mtl").write_text(Path("tex.mtl").read_text().replace("tex.png", "out.png"))
        argv = ["style", "in.obj", "--style", styled, "--probabilities", "top.npy", "-o", "out.obj"]
    else:
        argv = ["style", "in.obj", "--style", "brick.ply", "--probabilities", "top.npy", "--soft", "--feather",
                "0.1", "-o", "x.ply"]
    assert message in _error(capsys, argv)
