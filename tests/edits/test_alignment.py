"""Vertex order and p stay aligned through every operation.

p is a linear function of position, f(x) = 0.5 + 0.2 z. Barycentric
interpolation reproduces a linear function exactly on each triangle, so after
any operation p must equal f at the closest point of the input surface: off by
at most 0.2 x (distance to that surface). A shuffled p would be off by far more.
"""

import numpy as np
import pytest

import edits

SLOPE = 0.2


def f(X):
    return 0.5 + SLOPE * X[:, 2]


@pytest.fixture
def linear_hm(bumpy):
    from hl.highlighted_mesh import HighlightedMesh

    V, F = bumpy
    assert np.all((f(V) > 0) & (f(V) < 1))
    return HighlightedMesh(V, F, f(V).astype(np.float32))


OPS = {
    "extrude": lambda hm: edits.extrude(hm, 0.02),
    "extrude soft": lambda hm: edits.extrude(hm, 0.02, soft=True),
    "stretch": lambda hm: edits.stretch(hm, (0.1, 0, 0)),
    "stretch soft": lambda hm: edits.stretch(hm, (0.1, 0, 0), soft=True),
    "delete": lambda hm: edits.delete(hm, threshold=0.6),
    "select": lambda hm: edits.select(hm, threshold=0.4),
    "subdivide midpoint": lambda hm: edits.subdivide(hm, 2, "midpoint"),
    "subdivide loop": lambda hm: edits.subdivide(hm, 1, "loop"),
    "remesh": lambda hm: edits.remesh(hm, 0.02),
    "decimate": lambda hm: edits.decimate(hm, 500),
    "transfer": lambda hm: edits.transfer(hm, hm.V[::-1].copy(), (len(hm.V) - 1 - hm.F)[:, ::-1].copy()),
}


@pytest.mark.parametrize("name", list(OPS))
def test_p_stays_with_its_vertex(linear_hm, name):
    import igl

    hm = linear_hm
    out = OPS[name](hm)
    assert out.p.dtype == np.float32 and out.p.shape == (len(out.V),)
    if name.startswith(("extrude", "stretch")):
        np.testing.assert_array_equal(out.p, hm.p)  # vertices moved, each kept its own p
        np.testing.assert_array_equal(out.F, hm.F)
        return
    if name == "subdivide loop":  # input vertices keep their p; Loop moved them, so compare where they were
        np.testing.assert_array_equal(out.p[:len(hm.V)], hm.p)
        return
    dist = np.sqrt(igl.point_mesh_squared_distance(out.V, hm.V, hm.F)[0])
    error = np.abs(out.p.astype(np.float64) - f(out.V))
    assert np.all(error <= SLOPE * dist + 1e-6), f"worst excess {np.max(error - SLOPE * dist):.3g}"
    if name in ("delete", "select", "subdivide midpoint", "transfer"):
        assert error.max() < 1e-6  # vertices on the input surface: exact
