"""edits.style on per-vertex stylizations: identity cases, another meshing, feather, refusals."""

import logging

import numpy as np
import pytest

from edits import Look, style
from edits.styled import StyledHighlightedMesh, StyledMesh
from hl.errors import InputError
from hl.highlighted_mesh import GRAY, HighlightedMesh
from tests.edits.conftest import area_weighted_normals


def _diag(V):
    return float(np.linalg.norm(V.max(0) - V.min(0)))


@pytest.fixture
def styled(bumpy):
    """Text2Mesh's form: the same vertices displaced along the normals, with random colours."""
    V, F = bumpy
    rng = np.random.default_rng(7)
    N = area_weighted_normals(V, F)
    return StyledMesh(V + 0.01 * rng.normal(size=(len(V), 1)) * N, F, Look(vertex_colors=rng.random((len(V), 3))))


@pytest.fixture
def base(bumpy):
    """The input with its own vertex colours."""
    V, F = bumpy
    colors = np.random.default_rng(8).random((len(V), 3))
    return StyledHighlightedMesh(V, F, (V[:, 2] > 0.4).astype(np.float32), None, Look(vertex_colors=colors))


def _with_p(hm, value):
    return hm.replace(p=np.full(len(hm.V), value, np.float32))


def test_same_vertices_identity_and_untouched_vertices(base, styled):
    one, zero = style(_with_p(base, 1.0), styled), style(_with_p(base, 0.0), styled)
    np.testing.assert_array_equal(one.V, styled.V)
    np.testing.assert_array_equal(one.look.vertex_colors, styled.look.vertex_colors)
    np.testing.assert_array_equal(zero.V, base.V)
    np.testing.assert_array_equal(zero.look.vertex_colors, base.look.vertex_colors)
    out = style(base, styled)
    inside = base.p >= 0.5
    assert 0 < inside.sum() < len(inside)
    np.testing.assert_array_equal(out.F, base.F)                        # faces and vertex order kept
    np.testing.assert_array_equal(out.p, base.p)
    assert out.V[~inside].tobytes() == base.V[~inside].tobytes()        # bit-identical outside
    assert out.look.vertex_colors[~inside].tobytes() == base.look.vertex_colors[~inside].tobytes()
    np.testing.assert_array_equal(out.V[inside], styled.V[inside])
    np.testing.assert_array_equal(out.look.vertex_colors[inside], styled.look.vertex_colors[inside])


def test_soft_blends_by_p_and_a_plain_mesh_has_a_gray_base(hm_soft, styled):
    out = style(hm_soft, styled, soft=True)
    w = hm_soft.p.astype(np.float64)[:, None]
    np.testing.assert_allclose(out.V, hm_soft.V + w * (styled.V - hm_soft.V), atol=1e-12)
    np.testing.assert_allclose(out.look.vertex_colors, w * styled.look.vertex_colors + (1 - w) * GRAY, atol=1e-12)
    assert np.all(out.look.vertex_colors[hm_soft.p == 0] == GRAY)


def test_threshold_picks_the_region(hm_soft, styled):
    out = style(hm_soft, styled, threshold=0.8)
    moved = np.any(out.V != hm_soft.V, axis=1)
    assert np.all(hm_soft.p[moved] >= 0.8)
    np.testing.assert_array_equal(out.V[hm_soft.p >= 0.8], styled.V[hm_soft.p >= 0.8])


def test_field_is_dropped_once_the_style_moves_vertices(hm_field, styled):
    assert style(hm_field, styled).field is None
    flat = StyledMesh(hm_field.V, hm_field.F, Look(vertex_colors=styled.look.vertex_colors))
    assert style(hm_field, flat).field is hm_field.field    # colours only: the field still fits


def test_feather_ramps_across_the_boundary(sphere):
    """On a sphere with the region z >= 0, the weight follows the height across a band of width R."""
    V, F = sphere
    hm = HighlightedMesh(V, F, (V[:, 2] >= 0).astype(np.float32))
    red = StyledMesh(V, F, Look(vertex_colors=np.tile([1.0, 0.0, 0.0], (len(V), 1))))
    R = 0.2
    w = (style(hm, red, feather=R).look.vertex_colors[:, 0] - GRAY[0]) / (1 - GRAY[0])
    # geodesic distance to the equator is the latitude; the edge graph overestimates it a little
    s = np.arcsin(np.clip(V[:, 2], -1, 1)) / (R * _diag(V))
    assert np.all(w[s > 0.75] == 1) and np.all(w[s < -0.75] == 0)
    band = np.abs(s) < 0.3
    assert band.sum() > 20 and np.all((w[band] > 0) & (w[band] < 1))
    order = np.argsort(s)
    assert np.all(np.diff(w[order][band[order]]) > -0.15)           # rises with the height (edge-graph noise aside)
    hard = style(hm, red).look.vertex_colors[:, 0]
    assert set(np.unique(hard)) == {GRAY[0], 1.0}


@pytest.mark.parametrize("method", ["midpoint", "loop"])
def test_another_meshing_carries_colours_and_shape_exactly_at_shared_vertices(bumpy, method):
    """STYLED = a subdivision of MESH with its own colours (and, for midpoint, its new vertices displaced):
    at MESH's vertices the carried values are STYLED's there."""
    from edits.subdivide import subdivision_matrix

    V, F = bumpy
    S, F2 = subdivision_matrix(F, len(V), method)
    V2 = np.asarray(S @ V)
    n = len(V)
    if method == "midpoint":   # bumps between the old vertices, which stay where they are
        V2[n:] += 0.01 * area_weighted_normals(V2, F2)[n:]
    else:                      # loop moves the old vertices: MESH is the coarse mesh at their new places
        V = V2[:n].copy()
    c2 = np.random.default_rng(3).random((len(V2), 3))
    hm = HighlightedMesh(V, F, np.ones(n, np.float32))
    out = style(hm, StyledMesh(V2, F2, Look(vertex_colors=c2)))
    tol = 1e-6 * _diag(V)
    np.testing.assert_allclose(out.V, V2[:n], atol=tol, rtol=0)
    np.testing.assert_allclose(out.look.vertex_colors, c2[:n], atol=1e-6, rtol=0)
    zero = style(_with_p(hm, 0.0), StyledMesh(V2, F2, Look(vertex_colors=c2)))
    np.testing.assert_array_equal(zero.V, V)
    assert np.all(zero.look.vertex_colors == GRAY)


def test_another_meshing_moves_vertices_onto_the_styled_surface(bumpy):
    """A remeshing displaced outwards: every carried vertex lies on the styled surface (p = 1)."""
    import igl

    from edits.subdivide import subdivision_matrix

    V, F = bumpy
    S, F2 = subdivision_matrix(F, len(V), "loop")
    V2 = np.asarray(S @ V)
    V2 = V2 + 0.02 * area_weighted_normals(V2, F2)
    out = style(HighlightedMesh(V, F, np.ones(len(V), np.float32)), StyledMesh(V2, F2))
    d2, _, _ = igl.point_mesh_squared_distance(out.V, V2, F2)
    assert np.sqrt(d2).max() < 1e-9 * _diag(V)
    assert np.linalg.norm(out.V - V, axis=1).max() > 0.01 * _diag(V)


def test_the_form_is_logged(hm_hard, styled, caplog):
    from edits.subdivide import subdivision_matrix

    with caplog.at_level(logging.INFO, logger="edits"):
        style(hm_hard, styled)
        S, F2 = subdivision_matrix(hm_hard.F, len(hm_hard.V), "midpoint")
        style(hm_hard, StyledMesh(np.asarray(S @ hm_hard.V), F2))
    assert "has the input's vertices and faces (same order)" in caplog.text
    assert "is another meshing (2562 vertices, 5120 faces; the input has 642, 1280" in caplog.text


def test_another_object_is_refused_with_the_distance(hm_hard, sphere):
    V, F = sphere
    with pytest.raises(InputError, match=r"not a stylization of the input mesh: \d+% of .* \(up to \d+\.\d%\)"):
        style(hm_hard, StyledMesh(V * 0.5 + np.array([3.0, 0, 0]), F))
    same_topology = StyledMesh(hm_hard.V[::-1].copy(), hm_hard.F)        # same counts, vertices scrambled
    with pytest.raises(InputError, match="not a stylization"):
        style(hm_hard, same_topology)


def test_a_vertex_count_mismatch_that_is_not_a_remeshing_is_refused(hm_hard):
    from edits import delete

    part = delete(hm_hard)                                           # the object without its top
    with pytest.raises(InputError, match=rf"of the input's vertices lie more than 5% .* it has {len(part.V)} "
                                         rf"vertices, the input {len(hm_hard.V)}"):
        style(hm_hard, StyledMesh(part.V, part.F))
    assert style(hm_hard, StyledMesh(part.V, part.F), max_distance=2.0).look.kind == "vertex"  # the limit is a knob


@pytest.mark.parametrize("kwargs, message", [({"threshold": 1.5}, "threshold"), ({"feather": -0.1}, "feather"),
                                             ({"soft": True, "feather": 0.1}, "feather softens a hard boundary"),
                                             ({"max_distance": 0.0}, "max_distance")])
def test_bad_options(hm_hard, styled, kwargs, message):
    with pytest.raises(InputError, match=message):
        style(hm_hard, styled, **kwargs)


def test_the_look_rides_through_later_edits(base, styled):
    from edits import extrude, select, subdivide

    out = style(base, styled)
    moved = extrude(out, 0.01)
    assert isinstance(moved, StyledHighlightedMesh)
    np.testing.assert_array_equal(moved.look.vertex_colors, out.look.vertex_colors)  # same faces: kept as is
    part = select(out)
    kept = np.flatnonzero(out.p >= 0.5)
    np.testing.assert_allclose(part.look.vertex_colors, out.look.vertex_colors[kept], atol=1e-12)  # on the surface
    fine = subdivide(out, 1, "midpoint")
    np.testing.assert_allclose(fine.look.vertex_colors[:len(out.V)], out.look.vertex_colors, atol=1e-12)
