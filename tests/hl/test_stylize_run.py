"""`hl stylize` end to end with a tiny random CLIP: every output, reloadable, reproducible, resumable."""

import csv
import json

import numpy as np
import pytest
import trimesh
from PIL import Image

import hl
from hl.cli import main
from hl.stylize.config import style_config_from_dict, style_preset
from hl.stylize.field import StyleField
from hl.stylize.outputs import load_stylize_run, mode_of_ply
from hl.stylize.render import vertex_normals

ARGS = ["--prompt", "a blob made of wood", "--clip", "hl-tiny:random", "--iterations", "4", "--no-progress",
        "--seed", "7", "--preset", "fast", "--primary-view", "20,10"]


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "blob.obj"
    m = trimesh.creation.icosphere(subdivisions=2)
    m.vertices *= [1.0, 0.7, 0.5]
    m.export(path)
    return path


@pytest.fixture(scope="module")
def run(mesh_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "run"
    assert main(["stylize", str(mesh_file), "-o", str(out), "--format", "glb", "obj", *ARGS]) == 0
    return out


def test_run_directory_holds_every_output(run, mesh_file):
    for name in ["styled.ply", "styled.glb", "styled.obj", "colors.npy", "displacement.npy", "style_field.safetensors",
                 "style_field.json", "renders/final.png", "renders/progress.png", "loss.png", "log.csv",
                 "config.json", "run.json", "checkpoint.safetensors"]:
        assert (run / name).is_file(), name
    n = len(trimesh.load(mesh_file, process=False).vertices)
    colors, d = np.load(run / "colors.npy"), np.load(run / "displacement.npy")
    assert colors.dtype == np.float32 and colors.shape == (n, 3) and colors.min() >= 0 and colors.max() <= 1
    assert d.dtype == np.float32 and d.shape == (n,) and np.any(d != 0)
    assert [int(r["iteration"]) for r in csv.DictReader(open(run / "log.csv"))] == [1, 2, 3, 4]
    config = style_config_from_dict(json.loads((run / "config.json").read_text())).validate()
    assert config.optim.iterations == 4 and config.clip == "hl-tiny:random" and config.precision != "auto"
    assert config.render.raster_every == 1  # the automatic interval, resolved for this small mesh
    record = json.loads((run / "run.json").read_text())
    assert record["kind"] == "stylize" and record["status"] == "complete" and record["iterations_done"] == 4
    for png in ["renders/final.png", "renders/progress.png", "loss.png"]:
        image = np.asarray(Image.open(run / png))
        assert image.ndim == 3 and image.std() > 0


def test_styled_ply_is_the_same_vertex_form(run, mesh_file):
    source = trimesh.load(mesh_file, process=False)
    V, F = np.asarray(source.vertices), np.asarray(source.faces)
    styled = hl.load_mesh(run / "styled.ply")
    d = np.load(run / "displacement.npy")
    # the input's vertices in file order, moved along the input's vertex normals, in double precision
    assert np.array_equal(styled.F, F)
    assert np.array_equal(styled.V, V + d.astype(np.float64)[:, None] * vertex_normals(V, F))
    ply = trimesh.load(run / "styled.ply", process=False)
    expected = np.round(np.load(run / "colors.npy") * 255).astype(np.uint8)
    assert np.array_equal(ply.visual.vertex_colors[:, :3], expected)
    assert mode_of_ply(run / "styled.ply") == {"prompt": "a blob made of wood", "guidance": "clip", "mode": "whole"}
    loaded = load_stylize_run(run)
    assert np.array_equal(loaded["V"], styled.V) and np.array_equal(loaded["colors"], np.load(run / "colors.npy"))


def test_field_reloads_and_reproduces_the_outputs(run, mesh_file):
    V = trimesh.load(mesh_file, process=False).vertices
    colors, d = StyleField.load(run).query(V)
    assert np.array_equal(colors, np.load(run / "colors.npy")) and np.array_equal(d, np.load(run / "displacement.npy"))
    assert StyleField.load(run).meta["prompt"] == "a blob made of wood"


def test_same_seed_same_outputs_other_seed_others(run, mesh_file, tmp_path):
    assert main(["stylize", str(mesh_file), "-o", str(tmp_path / "again"), *ARGS]) == 0
    for name in ("colors.npy", "displacement.npy"):
        assert np.array_equal(np.load(tmp_path / "again" / name), np.load(run / name))
    other = [a if a != "7" else "8" for a in ARGS]
    assert main(["stylize", str(mesh_file), "-o", str(tmp_path / "other"), *other]) == 0
    assert not np.array_equal(np.load(tmp_path / "other" / "colors.npy"), np.load(run / "colors.npy"))


def test_the_automatic_scene_rebuild_interval_follows_the_mesh_size(mesh_file, monkeypatch):
    from hl.stylize import config as style_config
    from hl.stylize.stylizer import Stylizer

    assert style_config.auto_raster_every(style_config.AUTO_RASTER_FACES - 1) == 1
    assert style_config.auto_raster_every(style_config.AUTO_RASTER_FACES) == 4
    config = _config(1, raster_every=0)
    assert Stylizer(mesh_file, config, progress="none").config.render.raster_every == 1
    monkeypatch.setattr(style_config, "AUTO_RASTER_FACES", hl.load_mesh(mesh_file).n_faces)
    assert Stylizer(mesh_file, config, progress="none").config.render.raster_every == 4
    config.render.raster_every = 3  # a number given is kept
    assert Stylizer(mesh_file, config, progress="none").config.render.raster_every == 3


def _config(iterations, raster_every=1, threads=0, precision="fp32"):
    config = style_preset("fast", prompt="a ball made of stone", clip="hl-tiny:random", precision=precision,
                          threads=threads)
    config.optim.iterations, config.optim.seed, config.optim.checkpoint_every = iterations, 5, 2
    config.views.primary_view, config.render.resolution = (0.3, 0.1), 64
    config.render.raster_every = raster_every
    return config


@pytest.mark.parametrize("raster_every", [1, 2])
def test_resume_is_bit_identical_to_an_uninterrupted_run(mesh_file, tmp_path, raster_every):
    straight = hl.stylize(mesh_file, config=_config(5, raster_every), progress=False)
    hl.stylize(mesh_file, config=_config(3, raster_every), progress=False, run_dir=tmp_path / "r")  # stops at 3
    resumed = hl.stylize.resume(tmp_path / "r", progress=False, iterations=5)
    assert np.array_equal(resumed.colors, straight.colors)
    assert np.array_equal(resumed.displacement, straight.displacement)
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in straight.history]
    assert np.array_equal(np.load(tmp_path / "r" / "colors.npy"), straight.colors)


def test_same_seed_same_bits_per_precision_and_thread_count(mesh_file):
    for threads, precision in ((1, "fp32"), (2, "fp32"), (1, "bf16")):
        a, b = (hl.stylize(mesh_file, config=_config(2, threads=threads, precision=precision), progress=False)
                for _ in range(2))
        assert np.array_equal(a.colors, b.colors) and np.array_equal(a.displacement, b.displacement)
        assert a.config.threads == threads and a.config.precision == precision


def test_resume_refuses_other_options_naming_them(run, capsys):
    assert main(["stylize", "--resume", str(run), "--prompt", "x", "--seed", "3", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "drop --prompt, --seed" in err


def test_a_highlight_run_is_not_resumed_as_a_stylization(tmp_path, mesh_file, capsys):
    out = tmp_path / "h"
    assert main(["highlight", str(mesh_file), "-o", str(out), "--object", "ball", "--region", "top", "--clip",
                 "hl-tiny:random", "--iterations", "1", "--no-progress", "--bank-size", "4"]) == 0
    assert main(["stylize", "--resume", str(out)]) == 2
    assert "a highlight run, not a stylize run; continue it with: hl highlight --resume" in capsys.readouterr().err


def test_ctrl_c_stops_after_the_iteration_saves_and_resumes_exactly(mesh_file, tmp_path):
    import signal

    straight = hl.stylize(mesh_file, config=_config(5), progress=False)

    def press_ctrl_c(done, total):
        if done == 2:
            signal.raise_signal(signal.SIGINT)  # what a terminal's Ctrl-C does, mid-run

    with pytest.raises(hl.Interrupted) as stopped:
        hl.stylize(mesh_file, config=_config(5), progress=False, run_dir=tmp_path / "r", callback=press_ctrl_c)
    assert stopped.value.result.iterations_done == 2
    record = json.loads((tmp_path / "r" / "run.json").read_text())
    assert record["status"] == "interrupted" and record["iterations_done"] == 2
    assert (tmp_path / "r" / "styled.ply").is_file()  # the outputs so far
    resumed = hl.stylize.resume(tmp_path / "r", progress=False)
    assert np.array_equal(resumed.colors, straight.colors)
    assert np.array_equal(resumed.displacement, straight.displacement)
    assert json.loads((tmp_path / "r" / "run.json").read_text())["status"] == "complete"


def test_the_checkpoint_holds_n_by_4_snapshots_and_is_checked(run, mesh_file):
    import torch

    from hl.checkpoint import load_checkpoint
    from hl.errors import InputError
    from hl.stylize.field import StyleMLP

    config = style_config_from_dict(json.loads((run / "config.json").read_text()))
    n = len(trimesh.load(mesh_file, process=False).vertices)

    def fresh():
        mlp = StyleMLP()
        return mlp, torch.optim.Adam(mlp.parameters(), lr=config.optim.lr), torch.Generator()

    state = load_checkpoint(run / "checkpoint.safetensors", *fresh(), n_vertices=n, snapshot_shape=(4,))
    assert state.iteration == 4 and state.snapshots and all(v.shape == (n, 4) for _, v in state.snapshots)
    with pytest.raises(InputError, match="not a vector of probabilities"):  # read as a highlight's, it is refused
        load_checkpoint(run / "checkpoint.safetensors", *fresh(), n_vertices=n)
    with pytest.raises(InputError, match="extra.scene_displacement is missing"):
        load_checkpoint(run / "checkpoint.safetensors", *fresh(), n_vertices=n, snapshot_shape=(4,),
                        extra={"scene_displacement": (n,)})
