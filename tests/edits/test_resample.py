"""remesh, decimate, transfer: new vertices get p from the field or by interpolation."""

import numpy as np
import pytest

from edits import decimate, remesh, transfer
from hl.errors import InputError
from tests.edits.conftest import make_field


def _other_meshing(V_like):
    import trimesh

    m = trimesh.creation.uv_sphere(count=[24, 24])
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


@pytest.fixture
def sphere_hm(sphere):
    from hl.highlighted_mesh import HighlightedMesh

    V, F = sphere
    return HighlightedMesh(V, F, (V[:, 1] > 0.2).astype(np.float32))


@pytest.mark.parametrize("op", ["remesh", "decimate", "transfer"])
def test_with_a_field_p_is_the_field_at_the_new_vertices(hm_field, op):
    hm = hm_field
    if op == "remesh":
        out = remesh(hm, 0.03)
    elif op == "decimate":
        out = decimate(hm, 400)
    else:
        out = transfer(hm, *_other_meshing(hm.V))
    assert out.field is hm.field
    np.testing.assert_allclose(out.p, hm.field.query(out.V), atol=1e-6)
    assert len(out.V) != len(hm.V)


@pytest.mark.parametrize("c", [0.0, 0.3, 1.0])
def test_a_constant_region_transfers_exactly(sphere_hm, c):
    hm = sphere_hm.replace(p=np.full(len(sphere_hm.V), c, np.float32))
    V2, F2 = _other_meshing(hm.V)
    assert np.all(transfer(hm, V2, F2).p == np.float32(c))
    assert np.all(remesh(hm, 0.05).p == np.float32(c))
    assert np.all(decimate(hm, 300).p == np.float32(c))


def test_a_constant_field_transfers_exactly(sphere_hm):
    field = make_field(sphere_hm.V, constant=0.7)
    hm = sphere_hm.replace(p=field.query(sphere_hm.V), field=field)
    out = transfer(hm, *_other_meshing(hm.V))
    assert np.all(out.p == field.query(hm.V[:1])[0])


def test_interpolation_keeps_a_half_space_region(sphere_hm):
    hm = sphere_hm
    for out in (remesh(hm, 0.02), decimate(hm, 600), transfer(hm, *_other_meshing(hm.V))):
        assert out.field is None
        truth = out.V[:, 1] > 0.2
        agree = (out.p >= 0.5) == truth
        # only vertices within about one edge of the plane may disagree
        assert np.all(np.abs(out.V[~agree, 1] - 0.2) < 0.2)
        assert agree.mean() > 0.95


def test_remesh_reaches_the_edge_length(sphere_hm):
    from edits.region import bbox_diagonal

    out = remesh(sphere_hm, 0.1, absolute=True)
    e = np.sort(out.F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    lengths = np.linalg.norm(out.V[e[:, 0]] - out.V[e[:, 1]], axis=1)
    assert 0.07 < np.median(lengths) < 0.13
    rel = remesh(sphere_hm, 0.1 / bbox_diagonal(sphere_hm.V))
    assert abs(len(rel.V) - len(out.V)) < 0.05 * len(out.V)


def test_decimate_hits_the_face_count(sphere_hm):
    assert len(decimate(sphere_hm, 500).F) == 500
    assert decimate(sphere_hm, 10**6) is sphere_hm


@pytest.mark.parametrize("call", [lambda hm: remesh(hm, -1), lambda hm: remesh(hm, 1e-7),
                                  lambda hm: decimate(hm, 2), lambda hm: remesh(hm, 0.05, p_from="field"),
                                  lambda hm: transfer(hm, np.zeros((3, 3)), np.array([[0, 1, 2]]))])
def test_input_errors(sphere_hm, call):
    with pytest.raises(InputError):
        call(sphere_hm)
