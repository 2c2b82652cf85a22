"""Localised stylization: the region takes the style, the rest keeps MESH's own look exactly; bad input."""

import json

import numpy as np
import pytest
import trimesh

import hl
from hl.cli import main
from hl.highlighted_mesh import GRAY, write_mesh
from hl.stylize.config import style_preset
from hl.stylize.outputs import mode_of_ply
from hl.stylize.render import vertex_normals


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """blob.ply (with vertex colours), other.obj (another mesh, same vertex count), small.obj, a highlight run."""
    folder = tmp_path_factory.mktemp("within")
    m = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(m.vertices) * [1.0, 0.8, 0.6], np.asarray(m.faces)
    rng = np.random.default_rng(0)
    colors = np.concatenate([rng.integers(0, 256, (len(V), 3)), np.full((len(V), 1), 255)], axis=1).astype(np.uint8)
    write_mesh(folder / "blob.ply", V, F, vertex_colors=colors)
    write_mesh(folder / "other.obj", V * 1.1, F)
    write_mesh(folder / "small.obj", *(lambda s: (s.vertices, s.faces))(trimesh.creation.icosphere(subdivisions=1)))
    run = folder / "highlight"
    assert main(["highlight", str(folder / "blob.ply"), "-o", str(run), "--object", "blob", "--region", "top",
                 "--clip", "hl-tiny:random", "--iterations", "2", "--no-progress", "--bank-size", "4",
                 "--primary-view", "0,0"]) == 0
    p = (V[:, 1] > 0.2).astype(np.float32)
    np.save(folder / "top.npy", p)
    np.save(folder / "soft.npy", np.clip(V[:, 1] + 0.5, 0, 1).astype(np.float32))
    np.save(folder / "bad.npy", np.full(len(V), 1.5, np.float32))
    return {"folder": folder, "V": V, "F": F, "colors": colors[:, :3] / 255, "run": run, "p": p}


def _config(iterations=3, **within):
    config = style_preset("fast", prompt="target")
    config.optim.iterations, config.views.primary_view, config.render.resolution = iterations, (0.0, 0.3), 48
    for k, v in within.items():
        setattr(config.within, k, v)
    return config


def _target(n, seed=1):
    rng = np.random.default_rng(seed)
    return hl.StyleTargetGuidance(rng.random((n, 3)), 0.02 * rng.random(n))


def test_mask_keeps_the_rest_exactly_and_styles_the_region(files, tmp_path):
    V, F, p = files["V"], files["F"], files["p"]
    result = hl.stylize(files["folder"] / "blob.ply", within=files["folder"] / "top.npy",
                        config=_config(threshold=0.5, mode="mask"), guidance=_target(len(V)), progress=False,
                        run_dir=tmp_path / "s")
    out, inside = result.mesh, p >= 0.5
    assert np.array_equal(result.V[~inside], out.V[~inside])  # untouched: the input's positions, bit for bit
    assert np.array_equal(result.colors[~inside], files["colors"][~inside].astype(np.float32))  # its own colours
    assert np.all(result.displacement[~inside] == 0)
    raw_colors, raw_d = result.field.query(V)
    assert np.array_equal(result.colors[inside], raw_colors[inside])
    assert np.array_equal(result.displacement[inside], raw_d[inside]) and np.any(raw_d[inside] != 0)
    styled = hl.load_mesh(tmp_path / "s" / "styled.ply")
    assert np.array_equal(styled.V[~inside], V[~inside])
    record = mode_of_ply(tmp_path / "s" / "styled.ply")
    assert record["mode"] == "mask" and record["threshold"] == 0.5 and "top.npy" in record["within"]
    assert np.array_equal(np.load(tmp_path / "s" / "within_probabilities.npy"), p)


def test_soft_blends_by_p(files):
    V = files["V"]
    p = np.load(files["folder"] / "soft.npy")
    result = hl.stylize((V, files["F"]), within=p, config=_config(), guidance=_target(len(V)), progress=False)
    assert result.config.within.mode == "soft"
    raw_colors, raw_d = result.field.query(V)
    gray = np.tile(GRAY, (len(V), 1))  # arrays, not a file: no colours of its own, so hl's gray
    assert np.allclose(result.colors, p[:, None] * raw_colors + (1 - p[:, None]) * gray, atol=1e-6)
    assert np.allclose(result.displacement, p * raw_d, atol=1e-9)


def test_within_a_run_of_the_same_mesh_from_the_command_line(files, tmp_path):
    out = tmp_path / "s"
    assert main(["stylize", str(files["folder"] / "blob.ply"), "--prompt", "a blob made of moss", "--within",
                 str(files["run"]), "--threshold", "0.5", "-o", str(out), "--clip", "hl-tiny:random",
                 "--iterations", "2", "--preset", "fast", "--primary-view", "0,0", "--no-progress"]) == 0
    record = json.loads((out / "run.json").read_text())
    assert record["within"]["mode"] == "mask" and str(files["run"]) in record["within"]["within"]
    p = np.load(files["run"] / "probabilities.npy")
    styled, V = hl.load_mesh(out / "styled.ply"), files["V"]
    outside = p < 0.5
    assert np.array_equal(styled.V[outside], V[outside])
    assert np.array_equal(np.load(out / "colors.npy")[outside], files["colors"][outside].astype(np.float32))


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hl: error: "), err
    return err[0]


BASE = ["--clip", "hl-tiny:random", "--iterations", "1", "--no-progress", "--primary-view", "0,0"]


@pytest.mark.parametrize("case, needle", [
    ("empty prompt", "--prompt is empty"),
    ("run of another mesh (vertex count)", "a run of another mesh (162 vertices; this mesh has 42)"),
    ("run of another mesh (same count)", "a run of another mesh (its input's sha256 and geometry differ"),
    ("p out of [0, 1]", "values must lie in [0, 1]"),
    ("mesh without faces", "no faces"),
    ("two regions", "at most one of --within"),
    ("threshold without a region", "--threshold sets the mask of a region"),
])
def test_bad_input_one_line_exit_2_nothing_written(files, tmp_path, capsys, case, needle):
    folder = files["folder"]
    out = tmp_path / "out"
    faceless = tmp_path / "points.obj"
    faceless.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    argv = {
        "empty prompt": [str(folder / "blob.ply"), "--prompt", " "],
        "run of another mesh (vertex count)": [str(folder / "small.obj"), "--prompt", "x", "--within",
                                               str(files["run"])],
        "run of another mesh (same count)": [str(folder / "other.obj"), "--prompt", "x", "--within",
                                             str(files["run"])],
        "p out of [0, 1]": [str(folder / "blob.ply"), "--prompt", "x", "--within-probabilities",
                            str(folder / "bad.npy")],
        "mesh without faces": [str(faceless), "--prompt", "x"],
        "two regions": [str(folder / "blob.ply"), "--prompt", "x", "--within", str(files["run"]),
                        "--within-probabilities", str(folder / "top.npy")],
        "threshold without a region": [str(folder / "blob.ply"), "--prompt", "x", "--threshold", "0.5"],
    }[case]
    assert main(["stylize", *argv, "-o", str(out), *BASE]) == 2
    assert needle in _error(capsys)
    assert not out.exists()


def test_object_and_region_highlight_first_then_stylize_inside(files, tmp_path):
    out = tmp_path / "s"
    assert main(["stylize", str(files["folder"] / "blob.ply"), "--prompt", "a hat made of straw", "--object", "blob",
                 "--region", "hat", "--highlight-iterations", "1", "-o", str(out), "--clip", "hl-tiny:random",
                 "--iterations", "1", "--preset", "fast", "--primary-view", "0,0", "--no-progress"]) == 0
    assert (out / "highlight" / "probabilities.npy").is_file()  # an ordinary highlight run inside the stylize run
    record = json.loads((out / "run.json").read_text())
    assert record["within_run"] == str(out / "highlight") and record["within"]["mode"] == "soft"
    p = np.load(out / "highlight" / "probabilities.npy")
    assert np.array_equal(np.load(out / "within_probabilities.npy"), p)
    assert "hat" in mode_of_ply(out / "styled.ply")["within"]
