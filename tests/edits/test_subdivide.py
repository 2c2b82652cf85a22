import numpy as np
import pytest

from edits import subdivide
from hl.errors import InputError


def _edges(F):
    e = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return np.unique(e, axis=0)


def test_midpoint_carries_p_exactly_as_edge_averages(hm_soft):
    hm = hm_soft
    n = len(hm.V)
    out = subdivide(hm, 1, "midpoint")
    edges = _edges(hm.F)
    assert len(out.V) == n + len(edges) and len(out.F) == 4 * len(hm.F)
    np.testing.assert_array_equal(out.V[:n], hm.V)
    np.testing.assert_array_equal(out.p[:n], hm.p)
    # each new vertex is an edge midpoint, and its p is the mean of that edge's p
    mid = {tuple(np.round((hm.V[a] + hm.V[b]) / 2, 9)): (a, b) for a, b in edges}
    for v, p in zip(out.V[n:], out.p[n:]):
        a, b = mid[tuple(np.round(v, 9))]
        assert p == pytest.approx((float(hm.p[a]) + float(hm.p[b])) / 2, abs=1e-6)


def test_loop_keeps_old_vertices_and_their_p(hm_soft):
    hm = hm_soft
    out = subdivide(hm, 2, "loop")
    n = len(hm.V)
    assert len(out.F) == 16 * len(hm.F)
    np.testing.assert_array_equal(out.p[:n], hm.p)
    assert not np.allclose(out.V[:n], hm.V)  # Loop moves the old vertices
    assert 0 <= out.p.min() and out.p.max() <= 1
    # new p is a convex combination of neighbours: never outside the old range
    assert out.p.min() >= hm.p.min() - 1e-6 and out.p.max() <= hm.p.max() + 1e-6


def test_with_a_field_new_vertices_are_queried(hm_field):
    hm = hm_field
    n = len(hm.V)
    for method in ("midpoint", "loop"):
        out = subdivide(hm, 1, method)
        assert out.field is hm.field
        np.testing.assert_array_equal(out.p[:n], hm.p)
        np.testing.assert_allclose(out.p[n:], hm.field.query(out.V[n:]), atol=1e-6)
    matrix = subdivide(hm, 1, "midpoint", p_from="matrix")
    assert not np.allclose(matrix.p[n:], hm.field.query(matrix.V[n:]), atol=1e-3)


def test_reports_which_way(hm_field, hm_soft, caplog):
    import logging

    logger = logging.getLogger("edits")
    logger.addHandler(caplog.handler)  # the CLIs stop "edits" from propagating to the root logger
    caplog.set_level(logging.INFO, logger="edits")
    try:
        subdivide(hm_field, 1, "midpoint")
        subdivide(hm_soft, 1, "midpoint")
    finally:
        logger.removeHandler(caplog.handler)
    assert "from the saved field" in caplog.text and "subdivision matrix" in caplog.text


@pytest.mark.parametrize("kwargs", [dict(levels=0), dict(method="butterfly"), dict(levels=30),
                                    dict(p_from="field")])
def test_bad_arguments(hm_soft, kwargs):
    with pytest.raises(InputError):
        subdivide(hm_soft, **kwargs)


@pytest.mark.parametrize("method", ["loop", "midpoint"])
def test_unused_vertices_stay_put(hm_soft, method):
    # libigl's loop_matrix alone crashes on vertices that no face uses
    V = np.vstack([hm_soft.V, [[9.0, 9.0, 9.0]]])
    hm = hm_soft.replace(V=V, p=np.append(hm_soft.p, np.float32(0.25)))
    out = subdivide(hm, 1, method)
    reference = subdivide(hm_soft, 1, method)
    n = len(hm_soft.V)
    np.testing.assert_array_equal(out.V[n], [9.0, 9.0, 9.0])
    assert out.p[n] == np.float32(0.25)
    np.testing.assert_allclose(np.delete(out.V, n, axis=0), reference.V, atol=1e-12)
    np.testing.assert_array_equal(np.delete(out.p, n), reference.p)
