"""PLY outputs keep float64 coordinates, so an edit leaves unselected vertices exactly where they were."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from hl.highlighted_mesh import HighlightedMesh, write_mesh
from hl.mesh import load_mesh


def _fine_mesh() -> tuple[np.ndarray, np.ndarray]:
    """An icosphere moved to coordinates float32 cannot hold (a 1e-9 shift on a 1e3 offset)."""
    sphere = trimesh.creation.icosphere(subdivisions=1)
    V = np.asarray(sphere.vertices) / 3 + np.array([1000.0, -0.1, 1 / 7]) + 1e-9
    assert np.all(V.astype(np.float32).astype(np.float64) != V)  # every coordinate would round
    return V, np.asarray(sphere.faces, np.int64)


def _write_obj(path: Path, V, F) -> Path:
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in V] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_ply_round_trip_is_exact_in_every_reader(tmp_path):
    V, F = _fine_mesh()
    p = np.linspace(0, 1, len(V), dtype=np.float32)
    HighlightedMesh(V, F, p).save(tmp_path / "m.ply")
    assert b"property double x" in (tmp_path / "m.ply").read_bytes()[:400]
    assert np.array_equal(load_mesh(tmp_path / "m.ply").V, V)
    loaded = trimesh.load(tmp_path / "m.ply", process=False)
    assert np.array_equal(loaded.vertices, V) and np.array_equal(loaded.faces, F)
    assert np.array_equal(loaded.metadata["_ply_raw"]["vertex"]["data"]["highlight"], p)
    (tmp_path / "m.probabilities.npy").unlink()  # p from the PLY property alone
    assert np.array_equal(HighlightedMesh.load(tmp_path / "m.ply").p, p)

    pymeshlab = pytest.importorskip("pymeshlab")  # MeshLab's own PLY reader
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(tmp_path / "m.ply"))
    assert np.array_equal(ms.current_mesh().vertex_matrix(), V)
    assert np.allclose(ms.current_mesh().vertex_color_matrix()[:, :3] * 255, loaded.visual.vertex_colors[:, :3])


def test_face_colours_survive(tmp_path):
    V, F = _fine_mesh()
    colors = np.zeros((len(F), 4), np.uint8)
    colors[:, 0], colors[:, 3] = np.arange(len(F)) % 256, 255
    write_mesh(tmp_path / "seg.ply", V, F, face_colors=colors)
    loaded = trimesh.load(tmp_path / "seg.ply", process=False)
    assert loaded.visual.kind == "face" and np.array_equal(loaded.visual.face_colors, colors)
    assert np.array_equal(loaded.vertices, V)


@pytest.mark.parametrize("source", ["ply", "obj"])
def test_an_edit_leaves_unselected_vertices_bit_identical(tmp_path, source, capsys):
    from edits.cli import main as edit_main

    V, F = _fine_mesh()
    if source == "ply":
        write_mesh(tmp_path / "in.ply", V, F)
    else:
        _write_obj(tmp_path / "in.obj", V, F)
    region = V[:, 1] > np.median(V[:, 1])
    np.save(tmp_path / "p.npy", region.astype(np.float32))
    code = edit_main(["extrude", str(tmp_path / f"in.{source}"), "--probabilities", str(tmp_path / "p.npy"),
                      "--distance", "0.05", "-o", str(tmp_path / "out.ply")])
    assert code == 0, capsys.readouterr().err
    out = load_mesh(tmp_path / "out.ply").V
    assert np.array_equal(out[~region], V[~region])  # float32 would move them by ~3e-5 here
    assert np.all(np.linalg.norm(out[region] - V[region], axis=1) > 0)
