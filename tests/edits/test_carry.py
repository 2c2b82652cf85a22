import numpy as np

from edits import closest_point_probabilities, transfer


def _grid(n, jitter, seed):
    """A flat triangulated square [0,1]^2 at z=0 with jittered interior vertices."""
    import trimesh

    xs = np.linspace(0, 1, n)
    X, Y = np.meshgrid(xs, xs)
    V = np.c_[X.ravel(), Y.ravel(), np.zeros(n * n)]
    interior = (V[:, 0] > 0) & (V[:, 0] < 1) & (V[:, 1] > 0) & (V[:, 1] < 1)
    V[interior, :2] += np.random.default_rng(seed).uniform(-jitter, jitter, (interior.sum(), 2)) / n
    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            F += [[a, b, d], [a, d, c]]
    return V, np.array(F, dtype=np.int64)


def test_reproduces_p_at_the_vertices(hm_soft):
    p = closest_point_probabilities(hm_soft.V, hm_soft.F, hm_soft.p, hm_soft.V)
    np.testing.assert_allclose(p, hm_soft.p, atol=1e-6)


def test_linear_p_on_a_plane_is_exact_on_another_meshing():
    from hl.highlighted_mesh import HighlightedMesh

    V, F = _grid(12, 0.3, 0)
    V2, F2 = _grid(17, 0.3, 1)
    p = (0.2 + 0.5 * V[:, 0] + 0.25 * V[:, 1]).astype(np.float32)
    out = transfer(HighlightedMesh(V, F, p), V2, F2)
    np.testing.assert_allclose(out.p, 0.2 + 0.5 * V2[:, 0] + 0.25 * V2[:, 1], atol=1e-6)


def test_points_off_the_surface_use_the_closest_point():
    V, F = _grid(5, 0.0, 0)
    p = V[:, 0].astype(np.float32)
    # above the plane and beyond the edge x=1: closest point is on the edge, p = 1
    out = closest_point_probabilities(V, F, p, np.array([[0.25, 0.5, 3.0], [4.0, 0.5, 1.0]]))
    np.testing.assert_allclose(out, [0.25, 1.0], atol=1e-6)
