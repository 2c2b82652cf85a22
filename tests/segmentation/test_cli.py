"""hl-segment: reusing saved probabilities or runs optimises nothing; regions run the highlighter."""

import json

import numpy as np
import pytest
import trimesh

from segmentation.cli import main


@pytest.fixture
def mesh_file(tmp_path, blobs):
    V, F = blobs
    path = tmp_path / "blobs.obj"
    trimesh.Trimesh(V, F, process=False).export(path)
    return path


@pytest.fixture
def no_optimising(monkeypatch):
    """Make any attempt to run the highlighter fail the test."""
    import hl.highlighter
    import segmentation.regions

    def refuse(*args, **kwargs):
        raise AssertionError("the highlighter must not run when probabilities are reused")

    monkeypatch.setattr(hl.highlighter, "highlight", refuse)
    monkeypatch.setattr(hl.highlighter.Highlighter, "run", refuse)
    monkeypatch.setattr(segmentation.regions, "_run_one", refuse)


def save_maps(tmp_path, V):
    z = V[:, 2]
    upper = (1 / (1 + np.exp(-(z - 0.3) / 0.2))).astype(np.float32)
    np.save(tmp_path / "upper.npy", upper)
    np.save(tmp_path / "lower.probabilities.npy", 1 - upper)
    return [tmp_path / "upper.npy", tmp_path / "lower.probabilities.npy"]


def test_probabilities_are_reused_without_optimising(tmp_path, mesh_file, blobs, no_optimising, capsys):
    files = save_maps(tmp_path, blobs[0])
    out = tmp_path / "seg"
    code = main([str(mesh_file), "--probabilities", *map(str, files), "-o", str(out), "--smoothness", "0.5",
                 "--no-render"])
    assert code == 0
    record = json.loads((out / "labels.json").read_text())
    assert record["labels"] == {"0": "upper", "1": "lower"}  # names from the file names
    labels = np.load(out / "labels.npy")
    z = blobs[0][blobs[1]].mean(1)[:, 2]
    assert np.array_equal(labels, (z < 0).astype(np.int64))  # large λ: cut at the crease
    text = capsys.readouterr().out
    assert "energy" in text and "cycles" in text and "upper" in text
    assert not (out / "runs").exists()


def test_names_override_and_none_label(tmp_path, mesh_file, blobs, no_optimising):
    files = save_maps(tmp_path, blobs[0])
    out = tmp_path / "seg"
    assert main([str(mesh_file), "--probabilities", str(files[0]), "--names", "top", "--none-label",
                 "-o", str(out), "--no-render", "--min-part", "0.01"]) == 0
    record = json.loads((out / "labels.json").read_text())
    assert record["labels"] == {"0": "top", "1": "none"}
    assert record["graph_cut"]["none_label"] is True and record["graph_cut"]["min_part"] == 0.01


@pytest.mark.parametrize("extra, message", [
    (["--names", "a", "b", "c"], "3 class names for 2 probability maps"),
    (["--names", "a", "a"], "given twice"),
    (["--smoothness", "-1"], "--smoothness"),
    (["--jobs", "0"], "--jobs"),
])
def test_user_mistakes_exit_2_with_one_line(tmp_path, mesh_file, blobs, no_optimising, capsys, extra, message):
    files = save_maps(tmp_path, blobs[0])
    code = main([str(mesh_file), "--probabilities", *map(str, files), "-o", str(tmp_path / "o"), *extra])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("hl-segment: error:") and message in err[-1]


def test_wrong_length_probabilities_exit_2(tmp_path, mesh_file, no_optimising, capsys):
    np.save(tmp_path / "short.npy", np.zeros(10, np.float32))
    assert main([str(mesh_file), "--probabilities", str(tmp_path / "short.npy")]) == 2
    assert "vertices" in capsys.readouterr().err


def test_regions_need_an_object(tmp_path, mesh_file, capsys):
    assert main([str(mesh_file), "--regions", "head", "body"]) == 2
    assert "--object" in capsys.readouterr().err


def tiny_config():
    """The paper preset shrunk so that a real highlighter run takes a second or two."""
    from hl.config import HighlightConfig

    config = HighlightConfig()
    config.field.width, config.field.depth = 16, 1
    config.views.bank_size = 8
    config.views.n_views = 2
    config.render.resolution = 64
    config.optim.checkpoint_every = 0
    return config


@pytest.fixture(scope="module")
def regions_run(tmp_path_factory):
    """hl-segment --regions with a tiny random CLIP: one real (tiny) run per class."""
    pytest.importorskip("open_clip")
    import hl.config

    tmp = tmp_path_factory.mktemp("regions")
    mesh = tmp / "ball.obj"
    trimesh.creation.icosphere(subdivisions=2).export(mesh)
    out = tmp / "seg"
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(hl.config.PRESETS, "paper", tiny_config)
        code = main([str(mesh), "--object", "ball", "--regions", "top", "bottom", "-o", str(out),
                     "--clip", "hl-tiny:random", "--iterations", "2", "--no-progress", "--device", "cpu",
                     "--primary-view", "0,0"])
    return code, mesh, out


def test_regions_run_the_highlighter_per_class(regions_run):
    code, mesh, out = regions_run
    assert code == 0
    for name in ("top", "bottom"):
        run = out / "runs" / name
        assert (run / "probabilities.npy").is_file() and (run / "field.json").is_file()
    record = json.loads((out / "labels.json").read_text())
    assert record["labels"] == {"0": "top", "1": "bottom"}
    assert (out / "renders" / "segmentation.png").is_file()
    assert len(np.load(out / "labels.npy")) == 320


def test_runs_are_reused_without_optimising(regions_run, tmp_path, no_optimising):
    code, mesh, out = regions_run
    again = tmp_path / "again"
    assert main([str(mesh), "--runs", str(out / "runs" / "top"), str(out / "runs" / "bottom"),
                 "-o", str(again), "--no-render"]) == 0
    assert np.array_equal(np.load(again / "labels.npy"), np.load(out / "labels.npy"))
    record = json.loads((again / "labels.json").read_text())
    assert record["labels"] == {"0": "top", "1": "bottom"}  # names from each run's region


def test_runs_of_another_mesh_are_refused(regions_run, tmp_path, mesh_file, capsys):
    _, _, out = regions_run
    assert main([str(mesh_file), "--runs", str(out / "runs" / "top")]) == 2
    assert "different mesh" in capsys.readouterr().err


def test_existing_runs_are_not_overwritten(regions_run, capsys):
    _, mesh, out = regions_run
    assert main([str(mesh), "--object", "ball", "--regions", "top", "-o", str(out),
                 "--clip", "hl-tiny:random", "--iterations", "1"]) == 2
    assert "--runs" in capsys.readouterr().err


def test_parallel_jobs_give_the_same_probabilities(tmp_path):
    """--jobs N: the classes run in N worker processes; same result as one after another."""
    pytest.importorskip("open_clip")
    from hl.mesh import validate_mesh
    from segmentation.regions import highlight_classes

    m = trimesh.creation.icosphere(subdivisions=1)
    mesh = validate_mesh(m.vertices, m.faces)
    config = tiny_config()
    config.clip, config.device, config.optim.iterations = "hl-tiny:random", "cpu", 1
    config.views.primary_view = (0.0, 0.0)
    serial, _ = highlight_classes(mesh, "ball", ["top", "bottom"], config, jobs=1, progress=False)
    parallel, dirs = highlight_classes(mesh, "ball", ["top", "bottom"], config, jobs=2, progress=False,
                                       run_root=tmp_path / "runs")
    assert parallel.shape == (len(mesh.V), 2) and parallel.dtype == np.float32
    assert np.allclose(parallel, serial, atol=1e-5)
    assert all((d / "probabilities.npy").is_file() for d in dirs)
