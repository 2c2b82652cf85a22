"""merge_small_parts: islands join their best neighbour; nothing oscillates."""

import numpy as np

from segmentation import connected_parts, face_graph, merge_small_parts


def test_island_joins_surrounding_part(sphere):
    V, F = sphere
    g = face_graph(V, F)
    labels = (V[F].mean(1)[:, 2] > 0).astype(np.int64)
    island = np.argsort(np.linalg.norm(V[F].mean(1) - [0, 0, 1], axis=1))[:6]  # a patch on the upper cap
    labels[island] = 2
    out = merge_small_parts(labels, g.edges, g.length, g.area, 0.02)
    assert np.all(out[island] == 1)
    assert connected_parts(out, g.edges)[0] == 2


def test_small_parts_touching_each_other_merge_without_swapping(sphere):
    V, F = sphere
    g = face_graph(V, F)
    c = V[F].mean(1)
    labels = np.zeros(len(F), np.int64)
    near = np.argsort(np.linalg.norm(c - [0, 0, 1], axis=1))
    labels[near[:10]] = 1
    labels[near[:3]] = 2       # a small part inside another small part
    out = merge_small_parts(labels, g.edges, g.length, g.area, 0.05)
    assert np.all(out == 0)


def test_whole_small_component_keeps_its_label():
    # two separate triangles: each is a whole piece of the mesh, nothing to merge into
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 1, 0]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    g = face_graph(V, F)
    out = merge_small_parts(np.array([0, 1]), g.edges, g.length, g.area, 0.9)
    assert list(out) == [0, 1]


def test_zero_threshold_is_identity(sphere):
    V, F = sphere
    g = face_graph(V, F)
    labels = np.random.default_rng(0).integers(0, 3, len(F))
    assert np.array_equal(merge_small_parts(labels, g.edges, g.length, g.area, 0.0), labels)
