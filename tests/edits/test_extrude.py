import numpy as np
import pytest

from edits import extrude
from edits.region import bbox_diagonal
from hl.errors import InputError
from tests.edits.conftest import area_weighted_normals


def test_hard_moves_exactly_the_region_by_d_along_its_normal(hm_hard):
    hm = hm_hard
    N = area_weighted_normals(hm.V, hm.F)
    out = extrude(hm, 0.03)
    D = 0.03 * bbox_diagonal(hm.V)
    region = hm.p >= 0.5
    assert 0 < region.sum() < len(region)
    move = out.V - hm.V
    np.testing.assert_array_equal(move[~region], 0.0)
    np.testing.assert_allclose(move[region], D * N[region], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(move[region], axis=1), D, rtol=1e-12)
    np.testing.assert_array_equal(out.F, hm.F)
    np.testing.assert_array_equal(out.p, hm.p)


def test_hard_uses_the_threshold_and_absolute_units(hm_soft):
    hm = hm_soft
    out = extrude(hm, 0.1, absolute=True, threshold=0.7)
    moved = np.linalg.norm(out.V - hm.V, axis=1)
    region = hm.p >= 0.7
    assert 0 < region.sum() < (hm.p >= 0.5).sum()
    np.testing.assert_allclose(moved[region], 0.1, rtol=1e-12)
    np.testing.assert_array_equal(moved[~region], 0.0)


def test_soft_moves_every_vertex_by_p_times_d(hm_soft):
    hm = hm_soft
    N = area_weighted_normals(hm.V, hm.F)
    out = extrude(hm, -0.05, absolute=True, soft=True)
    np.testing.assert_allclose(out.V - hm.V, -0.05 * hm.p.astype(np.float64)[:, None] * N, atol=1e-12)
    np.testing.assert_array_equal(out.p, hm.p)


def test_field_is_dropped_when_vertices_move_and_kept_otherwise(hm_field):
    assert extrude(hm_field, 0.02).field is None
    assert extrude(hm_field, 0.0).field is hm_field.field


def test_unused_vertex_stays_put():
    from hl.highlighted_mesh import HighlightedMesh

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]], float)
    hm = HighlightedMesh(V, np.array([[0, 1, 2]]), np.ones(4, np.float32))
    out = extrude(hm, 1.0, absolute=True)
    np.testing.assert_allclose(out.V[:3, 2], 1.0)
    np.testing.assert_array_equal(out.V[3], V[3])


@pytest.mark.parametrize("bad", [dict(threshold=1.5), dict(distance=float("nan"))])
def test_bad_values_are_input_errors(hm_hard, bad):
    with pytest.raises(InputError):
        extrude(hm_hard, **{"distance": 0.02, **bad})
