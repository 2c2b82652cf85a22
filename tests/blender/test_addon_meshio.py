"""The add-on's own file handling, checked against hl's readers and numpy (no Blender needed).

The add-on cannot import hl or numpy inside Blender, so it writes OBJ and reads
.npy and PLY by hand; these tests hold those hand-written parts to what hl
itself reads and writes.
"""

from __future__ import annotations

import numpy as np
import pytest

from hl.highlighted_mesh import GRAY, HIGHLIGHT, ply_bytes
from hl.mesh import load_mesh
from tests.blender.addon_modules import load

meshio = load("meshio")
npy = load("npy")


def _polygon_mesh():
    """A cube of quads, one pentagon-topped prism side, and two loose vertices, in a scrambled order."""
    rng = np.random.default_rng(4)
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1],
                  [0.5, 1.5, 0.5], [3, 3, 3], [-2, 0.5, 0.1]], dtype=np.float32)
    polygons = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [3, 0, 4, 7],
                [2, 3, 8], [3, 7, 8], [7, 6, 8], [6, 2, 8]]
    polygons[0] = [0, 3, 8, 2, 1]  # a pentagon
    polygons[5] = [2, 8, 3]
    order = rng.permutation(len(V))  # Blender's order is whatever the user's edits left
    new_index = np.argsort(order)
    V = V[order]
    polygons = [[int(new_index[v]) for v in p] for p in polygons]
    starts = np.cumsum([0] + [len(p) for p in polygons[:-1]]).tolist()
    totals = [len(p) for p in polygons]
    loops = [v for p in polygons for v in p]
    return V, polygons, starts, totals, loops


def test_export_keeps_every_vertex_in_order_and_hl_fans_the_polygons(tmp_path):
    V, polygons, starts, totals, loops = _polygon_mesh()
    path = tmp_path / "m.obj"
    path.write_bytes(meshio.obj_bytes(V.ravel().tolist(), starts, totals, loops))
    mesh = load_mesh(path)
    np.testing.assert_array_equal(mesh.V, V.astype(np.float64))  # exact: repr of each float32's value
    assert mesh.n_vertices == len(V)  # the two loose vertices stay
    fans = [(p[0], p[k], p[k + 1]) for p in polygons for k in range(1, len(p) - 1)]
    np.testing.assert_array_equal(mesh.F, np.array(fans))
    owner = meshio.triangle_polygons(totals)
    assert len(owner) == meshio.n_triangles(totals) == mesh.n_faces
    for t, j in enumerate(owner):
        assert set(mesh.F[t]) <= set(polygons[j])


def test_export_bytes_depend_on_the_geometry_only():
    V, _, starts, totals, loops = _polygon_mesh()
    a = meshio.obj_bytes(V.ravel().tolist(), starts, totals, loops)
    assert a == meshio.obj_bytes(list(V.ravel()), list(starts), list(totals), list(loops))
    moved = V.copy()
    moved[3, 1] += np.float32(1e-3)
    assert meshio.sha256(a) != meshio.sha256(meshio.obj_bytes(moved.ravel().tolist(), starts, totals, loops))


def test_polygon_labels_take_the_label_with_most_area():
    V, polygons, starts, totals, loops = _polygon_mesh()
    flat = V.astype(np.float64).ravel().tolist()
    areas = meshio.fan_areas(flat, starts, totals, loops)
    fans = np.array([(p[0], p[k], p[k + 1]) for p in polygons for k in range(1, len(p) - 1)])
    T = V.astype(np.float64)[fans]
    expected_areas = 0.5 * np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    np.testing.assert_allclose(areas, expected_areas, rtol=1e-12)
    labels = [0] * len(areas)
    labels[0], labels[1], labels[2] = 1, 1, 2  # the pentagon's three triangles disagree
    result = meshio.polygon_labels(labels, totals, areas)
    pentagon = {1: areas[0] + areas[1], 2: areas[2]}
    assert result[0] == max(pentagon, key=pentagon.get)
    assert result[1:] == [0] * (len(polygons) - 1)
    assert meshio.polygon_labels([3, 3, 5], [5], None) == [3]


@pytest.mark.parametrize("array", [
    np.linspace(0, 1, 7, dtype=np.float32),
    np.arange(12, dtype=np.int64).reshape(4, 3) - 5,
    np.array([True, False, True]),
    np.random.default_rng(1).random((5, 3)).astype(np.float32),
    np.arange(6, dtype=">f8"),
    np.arange(3, dtype=np.int32),
])
def test_read_npy_matches_numpy(tmp_path, array):
    path = tmp_path / "a.npy"
    np.save(path, array)
    values, shape = npy.read_npy(path)
    assert shape == array.shape
    np.testing.assert_array_equal(np.array(values).reshape(shape), array.astype(array.dtype.newbyteorder("=")))


def test_read_npy_refuses_what_it_cannot_read(tmp_path):
    np.save(tmp_path / "o.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(npy.NpyError, match="unsupported dtype"):
        npy.read_npy(tmp_path / "o.npy")
    (tmp_path / "t.npy").write_bytes(np.lib.format.magic(1, 0) + b"\x10\x00{'descr': '<f4'")
    with pytest.raises(npy.NpyError, match="damaged"):
        npy.read_npy(tmp_path / "t.npy")
    np.save(tmp_path / "s.npy", np.zeros(100, np.float32))
    data = (tmp_path / "s.npy").read_bytes()
    (tmp_path / "s.npy").write_bytes(data[:-8])
    with pytest.raises(npy.NpyError, match="truncated"):
        npy.read_npy(tmp_path / "s.npy")
    (tmp_path / "n.npy").write_text("v 0 0 0\n")
    with pytest.raises(npy.NpyError, match="not a .npy"):
        npy.read_npy(tmp_path / "n.npy")


def test_read_ply_positions_of_hl_and_trimesh_files(tmp_path):
    import trimesh

    V = np.random.default_rng(2).normal(size=(30, 3))
    F = np.array([[0, i, i + 1] for i in range(1, 29)])
    p = np.linspace(0, 1, 30).astype(np.float32)
    (tmp_path / "hl.ply").write_bytes(ply_bytes(V, F, vertex_colors=np.full((30, 4), 200, np.uint8),
                                                vertex_attributes={"highlight": p}))
    np.testing.assert_array_equal(np.array(meshio.read_ply_positions(tmp_path / "hl.ply")).reshape(-1, 3), V)
    mesh = trimesh.Trimesh(V, F, process=False)
    for encoding in ("ascii", "binary"):
        mesh.export(tmp_path / f"{encoding}.ply", encoding=encoding)
        got = np.array(meshio.read_ply_positions(tmp_path / f"{encoding}.ply")).reshape(-1, 3)
        np.testing.assert_allclose(got, V, rtol=1e-6, atol=1e-6)
    # an element before the vertices (faces first) is stepped over
    header = "ply\nformat binary_little_endian 1.0\nelement face 2\nproperty list uchar int vertex_indices\n" \
             "element vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    faces = b"".join(np.uint8(3).tobytes() + np.array(f, "<i4").tobytes() for f in ([0, 1, 2], [2, 1, 0]))
    xyz = np.arange(9, dtype="<f4")
    (tmp_path / "faces_first.ply").write_bytes(header.encode() + faces + xyz.tobytes())
    assert list(meshio.read_ply_positions(tmp_path / "faces_first.ply")) == list(map(float, xyz))
    (tmp_path / "bad.ply").write_text("solid stl\n")
    with pytest.raises(meshio.PlyError):
        meshio.read_ply_positions(tmp_path / "bad.ply")


def test_same_positions_tolerance():
    a = [0.0, 0.0, 0.0, 2.0, 1.0, 1.0]
    assert meshio.same_positions(a, [x + 1e-7 for x in a])
    assert not meshio.same_positions(a, [0.0, 0.0, 0.0, 2.0, 1.0, 1.01])
    assert not meshio.same_positions(a, a[:3])


@pytest.mark.parametrize("row, axis", [((0, 0, 1), "z"), ((0, 1, 0), "y"), ((0, 0, -1), "-z"),
                                       ((-0.9, 0.1, 0.3), "-x"), ((0.2, -0.97, 0.1), "-y")])
def test_up_axis(row, axis):
    assert meshio.up_axis(row) == axis
    assert axis in meshio.UP_AXES


def test_colours_are_hls_blend_in_blenders_linear_space():
    np.testing.assert_array_equal(meshio.HIGHLIGHT, HIGHLIGHT)
    np.testing.assert_array_equal(meshio.GRAY, GRAY)
    p = np.array([0.0, 0.25, 1.0], np.float32)
    rgba = np.array(meshio.highlight_rgba_linear(p)).reshape(-1, 4)
    srgb = np.vectorize(meshio.linear_to_srgb)(rgba[:, :3].astype(np.float64))
    np.testing.assert_allclose(srgb, GRAY + p[:, None] * (HIGHLIGHT - GRAY), atol=1e-6)
    assert (rgba[:, 3] == 1).all()
    assert meshio.hex_to_linear("#ffffff") == (1.0, 1.0, 1.0, 1.0)
    assert meshio.srgb_to_linear(0.5) == pytest.approx(0.21404, abs=1e-5)  # the sRGB curve's value


def test_safe_name():
    assert meshio.safe_name(" shin guards/left ") == "shin_guards_left"
    assert meshio.safe_name("...") == "mesh"
