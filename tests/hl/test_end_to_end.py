"""`hl highlight` end to end with a tiny random CLIP: every output, reloadable, reproducible."""

import csv
import json

import numpy as np
import pytest
import trimesh
from PIL import Image

from hl.cli import main
from hl.field import HighlightField
from hl.run_dir import load_run

ARGS = ["--object", "ball", "--region", "top", "--clip", "hl-tiny:random", "--iterations", "6",
        "--no-progress", "--seed", "7"]


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "blob.obj"
    m = trimesh.creation.icosphere(subdivisions=3)
    m.vertices *= [1.0, 0.7, 0.5]
    m.export(path)
    return path


@pytest.fixture(scope="module")
def run(mesh_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "run"
    assert main(["highlight", str(mesh_file), "-o", str(out), *ARGS]) == 0
    return out


def test_run_directory_holds_every_output(run, mesh_file):
    for name in ["probabilities.npy", "highlight.ply", "field.safetensors", "field.json", "renders/final.png",
                 "renders/progress.png", "loss.png", "log.csv", "config.json", "run.json"]:
        assert (run / name).is_file(), name
    V = trimesh.load(mesh_file, process=False).vertices
    p = np.load(run / "probabilities.npy")
    assert p.dtype == np.float32 and p.shape == (len(V),) and np.all((p >= 0) & (p <= 1))
    rows = list(csv.DictReader(open(run / "log.csv")))
    assert [int(r["iteration"]) for r in rows] == list(range(1, 7))
    config = json.loads((run / "config.json").read_text())
    assert config["optim"]["iterations"] == 6 and config["views"]["primary_view"] is not None
    assert json.loads((run / "run.json").read_text())["status"] == "complete"
    for png in ["renders/final.png", "renders/progress.png", "loss.png"]:
        image = np.asarray(Image.open(run / png))
        assert image.ndim == 3 and image.std() > 0  # a real picture, not a blank


def test_ply_reopens_with_the_highlight_property(run, mesh_file):
    ply = trimesh.load(run / "highlight.ply", process=False)
    source = trimesh.load(mesh_file, process=False)
    assert np.allclose(ply.vertices, source.vertices, atol=1e-6) and np.array_equal(ply.faces, source.faces)
    values = ply.metadata["_ply_raw"]["vertex"]["data"]["highlight"]
    p = np.load(run / "probabilities.npy")
    assert np.array_equal(values.astype(np.float32), p)
    colors = ply.visual.vertex_colors[:, :3]
    assert np.all((colors == [204, 255, 0]).all(1) == (p >= 0.5))


def test_field_reloads_and_reproduces_probabilities(run, mesh_file):
    V = trimesh.load(mesh_file, process=False).vertices
    field = HighlightField.load(run)
    assert np.array_equal(field.query(V), np.load(run / "probabilities.npy"))
    assert field.meta["prompt"] == "A 3D render of a gray ball with highlighted top"
    hm = load_run(run)
    assert np.array_equal(hm.p, np.load(run / "probabilities.npy")) and hm.field is not None


def test_same_seed_same_probabilities(run, mesh_file, tmp_path):
    assert main(["highlight", str(mesh_file), "-o", str(tmp_path / "again"), *ARGS]) == 0
    assert np.array_equal(np.load(tmp_path / "again" / "probabilities.npy"), np.load(run / "probabilities.npy"))
    other = [a if a != "7" else "8" for a in ARGS]
    assert main(["highlight", str(mesh_file), "-o", str(tmp_path / "other"), *other]) == 0
    assert not np.array_equal(np.load(tmp_path / "other" / "probabilities.npy"), np.load(run / "probabilities.npy"))


def test_render_command(run, mesh_file, tmp_path):
    out = tmp_path / "view.png"
    assert main(["render", str(mesh_file), "--run", str(run), "-o", str(out), "--views", "2",
                 "--resolution", "64"]) == 0
    image = np.asarray(Image.open(out))
    assert image.shape == (64, 128, 3)


def test_python_api_matches_cli_shape(mesh_file):
    import hl

    config = hl.preset("paper", object="ball", region="top", clip="hl-tiny:random")
    config.optim.iterations = 2
    config.views.bank_size = 8
    result = hl.highlight(hl.load_mesh(mesh_file), config=config, progress=False)
    assert result.probabilities.shape == (642,) and result.iterations_done == 2
    assert len(result.history) == 2 and np.isfinite(result.history[-1]["similarity"])
    assert result.mesh.field is result.field
