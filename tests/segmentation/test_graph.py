"""Face adjacency, shared-edge lengths, concavity and crease-aware weights."""

import numpy as np

from segmentation.graph import face_graph, shared_edges


def test_closed_manifold_mesh_has_three_halves_per_face(sphere):
    V, F = sphere
    g = face_graph(V, F)
    assert g.edges.shape == (3 * len(F) // 2, 2)
    assert np.all(g.edges[:, 0] < g.edges[:, 1])
    assert len(np.unique(g.edges, axis=0)) == len(g.edges)
    degree = np.bincount(g.edges.ravel(), minlength=len(F))
    assert np.all(degree == 3)
    # every pair really shares two vertices
    shared = [len(set(F[a]) & set(F[b])) for a, b in g.edges[:50]]
    assert shared == [2] * 50
    assert np.all(g.weight > 0) and np.all(g.length > 0)
    assert not g.concave.any()  # a sphere has no valleys


def test_non_manifold_edge_connects_every_pair():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    pairs, ev = shared_edges(F, len(V))
    assert sorted(map(tuple, pairs)) == [(0, 1), (0, 2), (1, 2)]
    assert np.all(ev == [0, 1])


def test_valley_is_concave_and_cheap_to_cut():
    # a folded strip: two flat panels meeting along x = 0 in a valley (V shape), normals up
    xs = np.linspace(-1, 1, 5)
    ys = np.linspace(0, 1, 3)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    Z = 0.8 * np.abs(X)
    V = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    idx = np.arange(len(V)).reshape(len(xs), len(ys))
    F = []
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            a, b, c, d = idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]
            F += [[a, b, c], [a, c, d]]
    F = np.array(F)
    g = face_graph(V, F)
    centre_x = V[F].mean(1)[:, 0]
    across = np.sign(centre_x[g.edges[:, 0]]) != np.sign(centre_x[g.edges[:, 1]])
    assert g.concave[across].all()
    assert np.allclose(g.cos_dihedral[~across], 1.0)
    per_length = g.weight / g.length
    assert per_length[across].max() < 0.5 * per_length[~across].min()
    # the same fold turned inside out (a ridge) is convex
    ridge = face_graph(V, F[:, ::-1])
    assert not ridge.concave[across].any()


def test_two_blobs_crease_is_concave(blobs):
    V, F = blobs
    g = face_graph(V, F)
    z = V[F].mean(1)[:, 2]
    ring = np.sign(z[g.edges[:, 0]]) != np.sign(z[g.edges[:, 1]])
    assert ring.sum() == 48 and g.concave[ring].all()
    assert (g.weight / g.length)[ring].max() < 0.1 * np.median(g.weight / g.length)
