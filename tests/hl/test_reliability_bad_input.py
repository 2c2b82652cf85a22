"""Every bad input, through the real command-line entry points.

Each case runs ``hl`` / ``hl-edit`` / ``hl-segment`` (their console-script
``main``) and checks the project's convention: exit code 2, exactly one
``prog: error: ...`` line that names the file and the problem, no
traceback, and an output folder that holds nothing new. Inputs that hl
lets through (polygons, duplicate vertices, non-manifold edges, several
components) must exit 0 with a warning that says so.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from hl.cli import main as hl_main

TINY = ["--clip", "hl-tiny:random", "--no-progress", "--device", "cpu", "--bank-size", "16"]


# ----------------------------------------------------------------------------- helpers

def _tree(folder: Path) -> dict:
    """Every path under ``folder`` with its bytes (files) or None (folders)."""
    return {p.relative_to(folder).as_posix(): (p.read_bytes() if p.is_file() else None)
            for p in sorted(folder.rglob("*"))} if folder.exists() else {}


def _edit_main():
    try:
        from edits.cli import main
    except ImportError:
        pytest.skip("hl-edit (edits/cli.py) not yet available")
    return main


def _segment_main():
    try:
        from segmentation.cli import main
    except ImportError:
        pytest.skip("hl-segment (segmentation/cli.py) not yet available")
    return main


PROGS = {"hl": lambda: hl_main, "hl-edit": _edit_main, "hl-segment": _segment_main}


def run(prog: str, argv: list, capsys) -> tuple[int, str]:
    """(exit code, stderr) of ``prog argv`` run through its console-script function."""
    capsys.readouterr()
    code = PROGS[prog]()([str(a) for a in argv])
    return code, capsys.readouterr().err


def expect_error(code: int, err: str, prog: str, *words: str, strict: bool = True) -> str:
    """Exit 2, one error line containing every word (case-insensitive), no traceback; return that line.

    ``strict``: stderr holds nothing but ``prog: warning/info/error`` lines.
    """
    assert "Traceback" not in err, err
    assert code == 2, err
    errors = [line for line in err.splitlines() if line.startswith(f"{prog}: error: ")]
    assert len(errors) == 1, err
    for word in words:
        assert word.lower() in errors[0].lower(), f"{word!r} not in {errors[0]!r}"
    if strict:
        others = [line for line in err.splitlines() if line.strip() and not line.startswith(f"{prog}: ")]
        assert not others, err
    return errors[0]


@pytest.fixture
def out(tmp_path):
    """An empty output folder; the test fails if a bad input leaves anything in it."""
    folder = tmp_path / "out"
    folder.mkdir()
    yield folder
    assert _tree(folder) == {}, f"a failed command left files behind: {sorted(_tree(folder))}"


def _write_obj(path: Path, V, F, extra: str = "") -> Path:
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in V]
    lines += ["f " + " ".join(str(i + 1) for i in face) for face in F]
    path.write_text("\n".join(lines) + "\n" + extra)
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A folder of good and bad input files, made once; tests must not change it."""
    d = tmp_path_factory.mktemp("inputs")
    sphere = trimesh.creation.icosphere(subdivisions=1)
    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    _write_obj(d / "good.obj", V, F)
    mesh = trimesh.Trimesh(V, F, process=False)
    for ext in ("ply", "off", "glb"):
        mesh.export(d / f"good.{ext}")
    rng = np.random.default_rng(0)
    for ext in ("obj", "ply", "off", "glb"):
        data = (d / f"good.{ext}").read_bytes()
        cut = len(data) // 2
        if ext == "obj":  # cut inside a vertex line, after its first coordinate
            line = data.index(b"\nv ", len(data) // 4) + 1
            cut = data.index(b" ", line + 2)
        (d / f"truncated.{ext}").write_bytes(data[:cut])
        (d / f"corrupt.{ext}").write_bytes(rng.integers(0, 256, 3000, dtype=np.uint8).tobytes())
    (d / "empty.obj").write_bytes(b"")
    (d / "mesh.xyz").write_text("0 0 0\n1 0 0\n0 1 0\n")
    (d / "noextension").write_text("v 0 0 0\n")
    shutil.copy(d / "good.ply", d / "ply_named.obj")
    shutil.copy(d / "good.obj", d / "obj_named.ply")
    (d / "folder.obj").mkdir()
    _write_obj(d / "points.obj", V, np.zeros((0, 3), int))
    trimesh.PointCloud(V).export(d / "points.ply")
    _write_obj(d / "bad_index.obj", V, np.vstack([F, [[0, 1, len(V) + 4]]]))
    bad = trimesh.Trimesh(V, np.vstack([F, [[0, 1, len(V) + 4]]]), process=False, validate=False)
    bad.export(d / "bad_index.ply")
    Vn = V.copy()
    Vn[5, 1] = np.nan
    _write_obj(d / "nan.obj", Vn, F)
    Vi = V.copy()
    Vi[7, 2] = np.inf
    _write_obj(d / "inf.obj", Vi, F)
    _write_obj(d / "flat.obj", np.zeros_like(V), F)
    _write_obj(d / "collinear.obj", np.repeat(V[:, :1], 3, axis=1), F)
    box = trimesh.creation.box()
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    (d / "quads.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in box.vertices)
                                 + "".join("f " + " ".join(str(i + 1) for i in q) + "\n" for q in quads))
    # duplicates: vertex 0 repeated at the end and used by the first face; texture seams must not split vertices
    Vd = np.vstack([V, V[:1]])
    Fd = F.copy()
    Fd[0][Fd[0] == 0] = len(V)
    uv = "".join(f"vt {u:.3f} 0.5\n" for u in np.linspace(0, 1, 3))
    (d / "duplicates.obj").write_text(
        "".join(f"v {x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in Vd) + uv
        + "".join(f"f {a + 1}/{1 + k % 3} {b + 1}/{1 + (k + 1) % 3} {c + 1}/{1 + (k + 2) % 3}\n"
                  for k, (a, b, c) in enumerate(Fd)))
    fin = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1.0]])
    _write_obj(d / "nonmanifold.obj", fin, [[0, 1, 2], [0, 1, 3], [0, 1, 4]])
    _write_obj(d / "two_parts.obj", np.vstack([V, V + 3]), np.vstack([F, F + len(V)]))
    n = len(V)
    np.save(d / "p_good.npy", np.linspace(0, 1, n).astype(np.float32))
    np.save(d / "p_long.npy", np.full(n + 1, 0.5, np.float32))
    np.save(d / "p_text.npy", np.array(["x"] * n))
    np.save(d / "p_complex.npy", np.zeros(n, np.complex64))
    np.save(d / "p_nan.npy", np.r_[np.full(n - 1, 0.5), np.nan].astype(np.float32))
    np.save(d / "p_range.npy", np.r_[np.full(n - 1, 0.5), 1.5].astype(np.float32))
    np.save(d / "p_negative.npy", np.r_[np.full(n - 1, 0.5), -0.25].astype(np.float32))
    np.save(d / "p_objects.npy", np.array([None] * n, dtype=object), allow_pickle=True)
    np.save(d / "p_2d.npy", np.full((n, 2), 0.5, np.float32))
    good_p = (d / "p_good.npy").read_bytes()
    (d / "p_truncated.npy").write_bytes(good_p[:-9])
    np.savez(d / "p_archive.npz", p=np.zeros(n))
    shutil.copy(d / "p_archive.npz", d / "p_archive.npy")
    (d / "p_empty.npy").write_bytes(b"")
    (d / "p_text.txt").write_text("0.5\n" * n)
    return d


# ----------------------------------------------------------------------------- meshes

MESH_ERRORS = [
    ("missing.obj", "no such file"),
    ("folder.obj", "is a directory"),
    ("mesh.xyz", "unsupported mesh format '.xyz'"),
    ("noextension", "unsupported mesh format '(none)'"),
    ("ply_named.obj", "looks like a PLY file"),
    ("obj_named.ply", "looks like an OBJ file"),
    ("truncated.obj", "truncated"),
    ("truncated.ply", "corrupt or truncated"),
    ("truncated.off", "corrupt or truncated"),
    ("truncated.glb", "corrupt or truncated"),
    ("corrupt.obj", "not an OBJ file"),
    ("corrupt.ply", "not a PLY file"),
    ("corrupt.off", "not an OFF file"),
    ("corrupt.glb", "not a GLB file"),
    ("empty.obj", "file is empty"),
    ("points.obj", "no faces"),
    ("points.ply", "no faces"),
    ("bad_index.obj", "does not exist"),
    ("bad_index.ply", "do not exist"),
    ("nan.obj", "NaN or infinite"),
    ("inf.obj", "NaN or infinite"),
    ("flat.obj", "degenerate"),
    ("collinear.obj", "degenerate"),
]


@pytest.mark.parametrize("name, problem", MESH_ERRORS, ids=[m[0] for m in MESH_ERRORS])
def test_bad_mesh_highlight(inputs, out, capsys, name, problem):
    code, err = run("hl", ["highlight", inputs / name, "--object", "ball", "--region", "top",
                           "-o", out / "run", "--iterations", "1", *TINY], capsys)
    expect_error(code, err, "hl", name, problem)


@pytest.mark.parametrize("name, problem", [("nan.obj", "NaN"), ("truncated.ply", "truncated"),
                                           ("points.obj", "no faces")])
def test_bad_mesh_render_edit_segment(inputs, out, capsys, name, problem):
    code, err = run("hl", ["render", inputs / name, "-o", out / "x.png"], capsys)
    expect_error(code, err, "hl", name, problem)
    code, err = run("hl-edit", ["extrude", inputs / name, "--probabilities", inputs / "p_good.npy",
                                "-o", out / "x.ply"], capsys)
    expect_error(code, err, "hl-edit", name, problem)
    code, err = run("hl-segment", [inputs / name, "--probabilities", inputs / "p_good.npy",
                                   "-o", out / "seg"], capsys)
    expect_error(code, err, "hl-segment", name, problem)


def test_mesh_api_raises_only_input_error():
    import hl

    with pytest.raises(hl.InputError, match="NaN"):
        hl.validate_mesh([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], [[0, 1, 2]])
    with pytest.raises(hl.InputError, match="do not exist"):
        hl.validate_mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 3]])
    with pytest.raises(hl.InputError, match="not integers"):
        hl.validate_mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 1.5]])
    with pytest.raises(hl.InputError, match="no faces"):
        hl.validate_mesh([[0, 0, 0]], np.zeros((0, 3), int))
    with pytest.raises(hl.InputError, match="too large"):
        hl.validate_mesh([[0, 0, 0], [1e200, 0, 0], [0, 1e200, 0]], [[0, 1, 2]])


# ----------------------------------------------------------------------------- let through, with a warning

@pytest.mark.parametrize("name, note", [
    ("quads.obj", "triangulated 6 polygon faces"),
    ("duplicates.obj", "1 duplicate vertex (kept"),
    ("nonmanifold.obj", "1 non-manifold edge"),
    ("two_parts.obj", "2 connected components"),
])
def test_warned_mesh_proceeds(inputs, out, capsys, name, note):
    code, err = run("hl", ["render", inputs / name, "-o", out / "view.png", "--views", "1", "--resolution", "32"],
                    capsys)
    assert code == 0, err
    warnings = [line for line in err.splitlines() if line.startswith("hl: warning: ")]
    assert any(name in w and note in w for w in warnings), err
    assert (out / "view.png").is_file()
    (out / "view.png").unlink()


def test_notes_are_looked_for_only_when_asked(inputs):
    """A mesh already loaded and reported is checked again without the costly search for notes."""
    import hl

    mesh = hl.load_mesh(inputs / "two_parts.obj")
    assert any("2 connected components" in note for note in hl.validate_mesh(mesh.V, mesh.F).notes)
    again = hl.validate_mesh(mesh.V, mesh.F, notes=False)
    assert again.notes == [] and np.array_equal(again.V, mesh.V) and np.array_equal(again.F, mesh.F)
    with pytest.raises(hl.InputError, match="do not exist"):  # the checks themselves still run
        hl.validate_mesh(mesh.V, mesh.F + len(mesh.V), notes=False)


@pytest.mark.parametrize("unused, note", [(1, "1 vertex used by no face"), (2, "2 vertices used by no face")])
def test_notes_count_in_english(unused, note):
    """One of a thing is singular, several plural."""
    import hl

    V = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [5, 5, 5], [6, 6, 6]][:4 + unused]  # the last ones unused
    assert note in hl.validate_mesh(V, [[0, 1, 2], [0, 2, 3]]).notes


def test_obj_vertex_order_is_the_file_order(inputs):
    """Texture seams and duplicates must not split, merge or reorder vertices (p lines up with the file)."""
    import hl

    text = (inputs / "duplicates.obj").read_text().splitlines()
    V_file = np.array([[float(x) for x in ln.split()[1:4]] for ln in text if ln.startswith("v ")])
    mesh = hl.load_mesh(inputs / "duplicates.obj")
    assert np.array_equal(mesh.V, V_file)
    assert mesh.F[0].max() == len(V_file) - 1  # the face that uses the duplicate still does
    quads = hl.load_mesh(inputs / "quads.obj")
    assert quads.n_vertices == 8 and quads.n_faces == 12


def test_highlight_proceeds_on_polygons_and_duplicates(inputs, tmp_path, capsys):
    """A full (1-iteration) run with --overwrite over an older run: warnings, exit 0, one probability
    per vertex line of the file; the old run's outputs are replaced, the user's own files stay."""
    run_dir = tmp_path / "run"
    (run_dir / "renders").mkdir(parents=True)
    (run_dir / "notes.txt").write_text("mine")
    (run_dir / "checkpoint.safetensors").write_bytes(b"stale checkpoint of another run")
    (run_dir / "renders" / "progress.png").write_bytes(b"stale")
    code, err = run("hl", ["highlight", inputs / "duplicates.obj", "--object", "ball", "--region", "top",
                           "-o", run_dir, "--overwrite", "--iterations", "1", "--primary-view", "0,0", *TINY],
                    capsys)
    assert code == 0, err
    assert "1 duplicate vertex (kept" in err
    p = np.load(run_dir / "probabilities.npy")
    n_file = sum(ln.startswith("v ") for ln in (inputs / "duplicates.obj").read_text().splitlines())
    assert p.shape == (n_file,)
    assert oct((run_dir / "probabilities.npy").stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    assert (run_dir / "notes.txt").read_text() == "mine"
    assert (run_dir / "renders" / "progress.png").read_bytes()[:4] == b"\x89PNG"
    from safetensors import safe_open

    with safe_open(str(run_dir / "checkpoint.safetensors"), framework="pt") as f:
        assert json.loads(f.metadata()["hl"])["iteration"] == 1


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# ----------------------------------------------------------------------------- probability files

P_ERRORS = [
    ("p_long.npy", "has 43 values but the mesh has 42 vertices"),
    ("p_text.npy", "expected numbers"),
    ("p_complex.npy", "expected numbers"),
    ("p_nan.npy", "NaN"),
    ("p_range.npy", "[0, 1]"),
    ("p_negative.npy", "[0, 1]"),
    ("p_objects.npy", "python objects"),
    ("p_2d.npy", "one value per vertex"),
    ("p_truncated.npy", "truncated"),
    ("p_archive.npy", "npz archive"),
    ("p_empty.npy", "empty"),
    ("p_text.txt", "unsupported probabilities format '.txt'"),
    ("p_missing.npy", "no such file"),
]


@pytest.mark.parametrize("name, problem", P_ERRORS, ids=[p[0] for p in P_ERRORS])
def test_bad_probabilities(inputs, out, capsys, name, problem):
    code, err = run("hl", ["render", inputs / "good.obj", "--probabilities", inputs / name, "-o", out / "x.png"],
                    capsys)
    expect_error(code, err, "hl", name, problem)


@pytest.mark.parametrize("name, problem", [("p_long.npy", "43 values"), ("p_nan.npy", "NaN"),
                                           ("p_objects.npy", "python objects")])
def test_bad_probabilities_edit_and_segment(inputs, out, capsys, name, problem):
    code, err = run("hl-edit", ["extrude", inputs / "good.obj", "--probabilities", inputs / name,
                                "-o", out / "x.ply"], capsys)
    expect_error(code, err, "hl-edit", name, problem)
    code, err = run("hl-segment", [inputs / "good.obj", "--probabilities", inputs / "p_good.npy", inputs / name,
                                   "-o", out / "seg"], capsys)
    expect_error(code, err, "hl-segment", name, problem)


# ----------------------------------------------------------------------------- CLIP

@pytest.mark.parametrize("spec, problem", [
    ("nonsense", "expected ARCH:PRETRAINED"),
    ("ViT-Q-99:openai", "unknown CLIP architecture 'ViT-Q-99'"),
    ("ViT-B-32:nonsense", "no pretrained weights 'nonsense'"),
    ("hl-tiny:/no/such/weights.pt", "no such file"),
])
def test_unknown_clip(inputs, out, capsys, spec, problem):
    code, err = run("hl", ["highlight", inputs / "good.obj", "--object", "ball", "--region", "top",
                           "-o", out / "run", "--clip", spec, "--iterations", "1", "--no-progress"], capsys)
    expect_error(code, err, "hl", problem, strict=False)


def test_unreachable_clip_weights(inputs, out, capsys, monkeypatch):
    from hl.clip_model import _hub_cached

    if _hub_cached("ViT-B-32", "openai"):
        pytest.skip("ViT-B-32:openai is in the local cache")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    code, err = run("hl", ["highlight", inputs / "good.obj", "--object", "ball", "--region", "top",
                           "-o", out / "run", "--clip", "ViT-B-32:openai", "--iterations", "1", "--no-progress"],
                    capsys)
    expect_error(code, err, "hl", "could not fetch CLIP weights 'ViT-B-32:openai'", "--clip ViT-B-32:/path")


def test_clip_checkpoint_that_is_not_a_state_dict(inputs, out, tmp_path, capsys):
    path = tmp_path / "weights.pt"
    torch.save([1, 2, 3], path)
    code, err = run("hl", ["highlight", inputs / "good.obj", "--object", "ball", "--region", "top",
                           "-o", out / "run", "--clip", f"hl-tiny:{path}", "--iterations", "1", "--no-progress"],
                    capsys)
    expect_error(code, err, "hl", str(path), "not a CLIP state dict", strict=False)


# ----------------------------------------------------------------------------- hl-edit / hl-segment

def test_unknown_edit_op(inputs, out, capsys):
    code, err = run("hl-edit", ["extrdue", inputs / "good.obj", "--probabilities", inputs / "p_good.npy",
                                "-o", out / "x.ply"], capsys)
    expect_error(code, err, "hl-edit", "unknown operation 'extrdue'", "extrude")


def test_conflicting_region_sources(inputs, out, capsys):
    code, err = run("hl-edit", ["extrude", inputs / "good.obj", "--probabilities", inputs / "p_good.npy",
                                "--object", "ball", "--prompt", "top", "-o", out / "x.ply"], capsys)
    expect_error(code, err, "hl-edit", "exactly one region source", "--probabilities", "--object")
    code, err = run("hl-segment", [inputs / "good.obj", "--probabilities", inputs / "p_good.npy",
                                   "--runs", out, "-o", out / "seg"], capsys)
    expect_error(code, err, "hl-segment", "--runs", "--probabilities", "not allowed")


def test_render_takes_one_region_source(inputs, out, capsys):
    code, err = run("hl", ["render", inputs / "good.obj", "--probabilities", inputs / "p_good.npy",
                           "--run", out, "-o", out / "x.png"], capsys)
    expect_error(code, err, "hl", "--probabilities or --run, not both")


def test_missing_region_source(inputs, out, capsys):
    code, err = run("hl-edit", ["extrude", inputs / "good.obj", "-o", out / "x.ply"], capsys)
    expect_error(code, err, "hl-edit", "no region given")
    code, err = run("hl-edit", ["extrude", inputs / "good.obj", "--object", "ball", "-o", out / "x.ply"], capsys)
    expect_error(code, err, "hl-edit", "--object and --prompt go together")
    code, err = run("hl-segment", [inputs / "good.obj", "-o", out / "seg"], capsys)
    expect_error(code, err, "hl-segment", "one of the arguments", "--probabilities")
    code, err = run("hl-segment", [inputs / "good.obj", "--regions", "head", "-o", out / "seg"], capsys)
    expect_error(code, err, "hl-segment", "--regions needs --object")


def test_missing_mesh_or_prompt_for_highlight(inputs, out, capsys):
    code, err = run("hl", ["highlight", "--object", "ball", "--region", "top", "-o", out / "run"], capsys)
    expect_error(code, err, "hl", "give a mesh file or --example")
    code, err = run("hl", ["highlight", inputs / "good.obj", "--region", "top", "-o", out / "run"], capsys)
    expect_error(code, err, "hl", "--object and --region are required")
    code, err = run("hl", ["highlight", "--example", "nosuchmesh", "--object", "a", "--region", "b",
                           "-o", out / "run"], capsys)
    expect_error(code, err, "hl", "no such sample mesh")


def test_argparse_mistakes_are_one_line(inputs, out, capsys):
    code, err = run("hl", ["highlight", inputs / "good.obj", "--iterations", "many"], capsys)
    expect_error(code, err, "hl", "--iterations", "invalid int value: 'many'")
    code, err = run("hl", ["frobnicate"], capsys)
    expect_error(code, err, "hl", "invalid choice: 'frobnicate'")
    code, err = run("hl-segment", [inputs / "good.obj", "--probabilities", inputs / "p_good.npy",
                                   "--smoothness", "lots"], capsys)
    expect_error(code, err, "hl-segment", "--smoothness")


def test_out_of_range_settings(inputs, out, capsys):
    for flag, value, problem in [("--iterations", "-3", "iterations must be >= 0"), ("--lr", "0", "learning rate"),
                                 ("--views", "0", "views must be >= 1"), ("--primary-view", "10,95", "elevation"),
                                 ("--device", "tpu", "device"), ("--field-budget", "lots", "--field-budget"),
                                 ("--checkpoint-every", "-1", "checkpoint")]:
        code, err = run("hl", ["highlight", inputs / "good.obj", "--object", "ball", "--region", "top",
                               "-o", out / "run", flag, value, *TINY[:2]], capsys)
        expect_error(code, err, "hl", problem)


# ----------------------------------------------------------------------------- output paths

def _can_create_in(folder: Path) -> bool:
    try:
        (folder / ".hl-probe").write_bytes(b"")
    except OSError:
        return False
    (folder / ".hl-probe").unlink()
    return True


@pytest.fixture
def unwritable(tmp_path):
    """A folder this process cannot create files in (chmod, or /proc when running as root)."""
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if not _can_create_in(locked):
            yield locked
            return
        for candidate in (Path("/proc"), Path("/sys")):
            if candidate.is_dir() and not _can_create_in(candidate):
                yield candidate
                return
        pytest.skip("no folder here refuses writes (root without /proc)")
    finally:
        locked.chmod(0o700)


def test_output_folder_that_cannot_be_created(inputs, tmp_path, capsys):
    # missing folders of -o are created (tests/hl/test_output_parents.py), but not through a file
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder")
    missing = blocker / "no" / "such"
    code, err = run("hl", ["highlight", inputs / "good.obj", "--object", "ball", "--region", "top",
                           "-o", missing / "run", *TINY], capsys)
    expect_error(code, err, "hl", str(blocker), "is not a directory")
    code, err = run("hl", ["render", inputs / "good.obj", "-o", missing / "x.png"], capsys)
    expect_error(code, err, "hl", str(blocker), "is not a directory")
    code, err = run("hl-edit", ["extrude", inputs / "good.obj", "--probabilities", inputs / "p_good.npy",
                                "-o", missing / "x.ply"], capsys)
    expect_error(code, err, "hl-edit", str(blocker), "is not a directory")
    code, err = run("hl-segment", [inputs / "good.obj", "--probabilities", inputs / "p_good.npy",
                                   "-o", missing / "seg"], capsys)
    expect_error(code, err, "hl-segment", str(blocker), "is not a directory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker"]


def test_output_folder_not_writable(inputs, unwritable, capsys):
    before = _tree(unwritable) if unwritable.is_relative_to(Path(os.sep, "tmp")) else None
    code, err = run("hl", ["highlight", inputs / "good.obj", "--object", "ball", "--region", "top",
                           "-o", unwritable / "run", *TINY], capsys)
    expect_error(code, err, "hl", str(unwritable), "not writable")
    code, err = run("hl", ["render", inputs / "good.obj", "-o", unwritable / "x.png"], capsys)
    expect_error(code, err, "hl", str(unwritable), "not writable")
    code, err = run("hl-edit", ["extrude", inputs / "good.obj", "--probabilities", inputs / "p_good.npy",
                                "-o", unwritable / "x.ply"], capsys)
    expect_error(code, err, "hl-edit", str(unwritable), "not writable")
    if before is not None:
        assert _tree(unwritable) == before


def test_segment_output_folder_not_writable(inputs, unwritable, capsys):
    code, err = run("hl-segment", [inputs / "good.obj", "--probabilities", inputs / "p_good.npy",
                                   "-o", unwritable / "seg", "--no-render"], capsys)
    expect_error(code, err, "hl-segment", "not writable")


def test_render_output_must_be_png(inputs, out, capsys):
    code, err = run("hl", ["render", inputs / "good.obj", "-o", out / "x.jpg"], capsys)
    expect_error(code, err, "hl", "x.jpg", "must be a .png")


# ----------------------------------------------------------------------------- no data lost

def test_non_empty_run_dir_is_refused(inputs, tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "notes.txt").write_text("mine")
    before = _tree(run_dir)
    code, err = run("hl", ["highlight", inputs / "good.obj", "--object", "ball", "--region", "top",
                           "-o", run_dir, *TINY], capsys)
    expect_error(code, err, "hl", str(run_dir), "not empty", "--overwrite", "--resume")
    assert _tree(run_dir) == before


def test_run_dir_that_is_a_file_is_refused(inputs, tmp_path, capsys):
    target = tmp_path / "run"
    target.write_text("precious")
    code, err = run("hl", ["highlight", inputs / "good.obj", "--object", "ball", "--region", "top",
                           "-o", target, *TINY], capsys)
    expect_error(code, err, "hl", str(target), "not a directory")
    assert target.read_text() == "precious"


def test_overwrite_never_writes_over_the_input_mesh(inputs, tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    mesh = run_dir / "highlight.ply"
    shutil.copy(inputs / "good.ply", mesh)
    before = _tree(run_dir)
    code, err = run("hl", ["highlight", mesh, "--object", "ball", "--region", "top", "-o", run_dir, "--overwrite",
                           "--iterations", "1", "--primary-view", "0,0", *TINY], capsys)
    expect_error(code, err, "hl", "input mesh", "written over", strict=False)
    assert _tree(run_dir) == before


def test_edit_never_writes_over_its_input(inputs, tmp_path, capsys):
    mesh = tmp_path / "m.ply"
    shutil.copy(inputs / "good.ply", mesh)
    before = mesh.read_bytes()
    code, err = run("hl-edit", ["extrude", mesh, "--probabilities", inputs / "p_good.npy", "-o", mesh], capsys)
    expect_error(code, err, "hl-edit", "overwrite an input")
    assert mesh.read_bytes() == before


# ----------------------------------------------------------------------------- resume inputs

def _fake_run(folder: Path, mesh: Path, config: dict | None = None, record: dict | None = None) -> Path:
    from hl.config import config_to_dict, preset
    from hl.run_dir import _sha256

    folder.mkdir()
    c = preset("paper")
    c.object, c.region, c.clip = "ball", "top", "hl-tiny:random"
    c.device, c.optim.iterations, c.views.primary_view = "cpu", 2, (0.0, 0.0)
    (folder / "config.json").write_text(json.dumps(config if config is not None else config_to_dict(c)))
    base = {"mesh": str(mesh.resolve()), "mesh_sha256": _sha256(mesh), "status": "interrupted"}
    (folder / "run.json").write_text(json.dumps(record if record is not None else base))
    return folder


def test_resume_bad_run_dirs(inputs, tmp_path, capsys):
    from hl.config import config_to_dict, preset

    code, err = run("hl", ["highlight", "--resume", tmp_path / "nothing"], capsys)
    expect_error(code, err, "hl", "nothing", "no such run directory")

    empty = tmp_path / "empty"
    empty.mkdir()
    code, err = run("hl", ["highlight", "--resume", empty], capsys)
    expect_error(code, err, "hl", "not a highlight run directory")

    garbage = _fake_run(tmp_path / "garbage", inputs / "good.obj")
    (garbage / "config.json").write_bytes(b"\xff\xfe\x00garbage")
    code, err = run("hl", ["highlight", "--resume", garbage], capsys)
    expect_error(code, err, "hl", "config.json", "damaged")

    config = config_to_dict(preset("paper"))
    config["optim"]["iterations"] = "many"
    typed = _fake_run(tmp_path / "typed", inputs / "good.obj", config=config)
    code, err = run("hl", ["highlight", "--resume", typed], capsys)
    expect_error(code, err, "hl", "config.optim.iterations", "expected an integer")

    config = config_to_dict(preset("paper"))
    config["surprise"] = 1
    unknown = _fake_run(tmp_path / "unknown", inputs / "good.obj", config=config)
    code, err = run("hl", ["highlight", "--resume", unknown], capsys)
    expect_error(code, err, "hl", "unknown setting", "surprise")

    config = config_to_dict(preset("paper"))
    config.update(object="ball", region="top", clip="hl-tiny:random")
    config["render"]["highlight_color"] = [2.0, 0.5]
    ranged = _fake_run(tmp_path / "ranged", inputs / "good.obj", config=config)
    code, err = run("hl", ["highlight", "--resume", ranged], capsys)
    expect_error(code, err, "hl", "colours must be three numbers in [0, 1]")

    changed_mesh = tmp_path / "m.obj"
    shutil.copy(inputs / "good.obj", changed_mesh)
    changed = _fake_run(tmp_path / "changed", changed_mesh)
    changed_mesh.write_text(changed_mesh.read_text() + "# edited\n")
    code, err = run("hl", ["highlight", "--resume", changed], capsys)
    expect_error(code, err, "hl", "changed since the run started")

    code, err = run("hl", ["highlight", "--resume", changed, "--clip", "hl-tiny:random"], capsys)
    expect_error(code, err, "hl", "--resume", "drop --clip")


def test_resume_damaged_checkpoint(inputs, tmp_path, capsys):
    folder = _fake_run(tmp_path / "run", inputs / "good.obj")
    (folder / "checkpoint.safetensors").write_bytes(os.urandom(500))
    before = _tree(folder)
    code, err = run("hl", ["highlight", "--resume", folder, "--no-progress"], capsys)
    expect_error(code, err, "hl", "checkpoint.safetensors", "damaged or not an hl checkpoint", strict=False)
    assert _tree(folder) == before


# ----------------------------------------------------------------------------- bugs are not input errors

def test_internal_bug_keeps_its_traceback(inputs, out, monkeypatch):
    import hl.render

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(hl.render, "render_grid", broken)
    with pytest.raises(ZeroDivisionError):
        hl_main(["render", str(inputs / "good.obj"), "-o", str(out / "x.png")])


def test_console_script_exit_code_and_single_line(inputs, out):
    """The installed ``hl`` executable itself: exit 2, one stderr line, no traceback."""
    import subprocess
    import sys

    script = Path(sys.executable).with_name("hl")
    if not script.exists():
        pytest.skip("hl console script not installed next to this interpreter")
    done = subprocess.run([str(script), "highlight", str(inputs / "nan.obj"), "--object", "a", "--region", "b",
                           "-o", str(out / "run")], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, HF_HUB_OFFLINE="1"))
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and done.stderr.startswith("hl: error: "), done.stderr
    assert "nan.obj" in done.stderr


# ----------------------------------------------------------------------------- known holes in hl-segment (reported)

def test_segment_regions_with_unreachable_clip_writes_nothing(inputs, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    folder = tmp_path / "out"
    folder.mkdir()
    code, err = run("hl-segment", [inputs / "good.obj", "--object", "ball", "--regions", "top", "bottom",
                                   "--clip", "ViT-B-32:openai", "-o", folder / "seg", "--iterations", "1",
                                   "--no-progress"], capsys)
    expect_error(code, err, "hl-segment", "could not fetch CLIP weights", strict=False)
    assert _tree(folder) == {}


def test_segment_refuses_a_non_empty_output_folder(inputs, tmp_path, capsys):
    folder = tmp_path / "seg"
    folder.mkdir()
    (folder / "labels.npy").write_bytes(b"the user's own file")
    code, err = run("hl-segment", [inputs / "good.obj", "--probabilities", inputs / "p_good.npy",
                                   "-o", folder, "--no-render"], capsys)
    assert (folder / "labels.npy").read_bytes() == b"the user's own file"
    expect_error(code, err, "hl-segment", "not empty")
