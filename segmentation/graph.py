"""The face graph of a mesh: faces are nodes, shared mesh edges are graph edges.

:func:`face_graph` builds, in one vectorised pass, everything the graph cut
needs: which faces touch, the length of the edge they share, the dihedral
angle across it (and whether the crease is concave), each face's area, and
the smoothness weight of cutting there.

Smoothness weight (the classic mesh-segmentation weighting, Katz & Tal 2003;
Shlafman et al. 2002): an edge between faces with unit normals n_f, n_g has
angular distance ``d = eta * (1 - n_f . n_g)`` with ``eta = 1`` across a
concave crease and ``eta = convex_weight`` (default 0) across a convex one,
so concave creases look "farther" than convex ones of the same angle. The
weight of cutting the edge is

    w = (length / sqrt(total area)) / (1 + d / mean(d))

Long, flat edges are expensive to cut; short, sharply concave ones are
cheap, so boundaries settle into the creases between parts. Lengths are
measured against ``sqrt(total area)`` so that λ means the same on a mesh at
any scale and (roughly) any resolution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Relative weight of a convex crease's angular distance. Katz & Tal use 0.1-0.2; the
#: calibration (benchmarks/eval_segmentation.py) was better with 0: only concave creases
#: (the "minima rule" of part boundaries) make cuts cheaper.
CONVEX_WEIGHT = 0.0


@dataclass
class FaceGraph:
    """Face adjacency of a triangle mesh with the quantities the graph cut needs.

    Attributes
    ----------
    edges : (e, 2) int64
        Pairs of face indices that share a mesh edge, ``edges[:, 0] < edges[:, 1]``.
        At a non-manifold edge every pair of its faces is connected.
    length : (e,) float64
        Length of the shared mesh edge.
    cos_dihedral : (e,) float64
        ``n_f . n_g`` of the two faces' unit normals (1 = flat).
    concave : (e,) bool
        The surface folds inwards across the edge (a valley).
    weight : (e,) float64
        Smoothness weight of cutting the edge (module docstring), > 0.
    area : (m,) float64
        Face areas.
    """

    edges: np.ndarray
    length: np.ndarray
    cos_dihedral: np.ndarray
    concave: np.ndarray
    weight: np.ndarray
    area: np.ndarray

    @property
    def n_faces(self) -> int:
        return len(self.area)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    def adjacency(self, weights: np.ndarray | None = None):
        """Symmetric ``scipy.sparse.csr_matrix`` (m, m) holding ``weights`` (default 1)."""
        from scipy.sparse import coo_matrix

        m = self.n_faces
        w = np.ones(self.n_edges) if weights is None else np.asarray(weights, dtype=np.float64)
        i, j = self.edges[:, 0], self.edges[:, 1]
        return coo_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(m, m)).tocsr()


def shared_edges(F: np.ndarray, n_vertices: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of faces that share a mesh edge, and that edge's two vertices.

    Parameters
    ----------
    F : (m, 3) int64
    n_vertices : int, optional
        ``F.max() + 1`` when not given.

    Returns
    -------
    pairs : (e, 2) int64
        Face indices, ``pairs[:, 0] < pairs[:, 1]``; every pair of faces
        around a non-manifold edge.
    edge_vertices : (e, 2) int64
        The shared edge of each pair (sorted vertex indices).
    """
    F = np.asarray(F, dtype=np.int64)
    n = int(F.max()) + 1 if n_vertices is None else int(n_vertices)
    half = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)  # half-edge h belongs to face h // 3
    key = half[:, 0] * n + half[:, 1]
    order = np.argsort(key, kind="stable")
    key_sorted = key[order]
    start = np.flatnonzero(np.r_[True, key_sorted[1:] != key_sorted[:-1]])
    count = np.diff(np.r_[start, len(key_sorted)])

    # Manifold edges (two faces): one pair each, fully vectorised.
    s2 = start[count == 2]
    a, b = order[s2], order[s2 + 1]
    pair_halves = [np.stack([a, b], axis=1)]
    # Non-manifold edges (three or more faces): every pair around the edge (rare).
    for c in np.unique(count[count > 2]):
        sc = start[count == c]
        iu, ju = np.triu_indices(int(c), k=1)
        pair_halves.append(np.stack([order[sc[:, None] + iu].ravel(), order[sc[:, None] + ju].ravel()], axis=1))
    halves = np.concatenate(pair_halves)
    pairs = halves // 3
    edge_vertices = half[halves[:, 0]]
    keep = pairs[:, 0] != pairs[:, 1]  # a face with a repeated vertex can meet itself
    pairs, edge_vertices = np.sort(pairs[keep], axis=1), edge_vertices[keep]
    return pairs, edge_vertices


def face_graph(V: np.ndarray, F: np.ndarray, convex_weight: float = CONVEX_WEIGHT) -> FaceGraph:
    """Build the face graph with crease-aware smoothness weights.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    convex_weight : float
        Factor on the angular distance of convex creases (1 treats convex
        and concave alike; 0 ignores convex creases).

    Returns
    -------
    FaceGraph

    Examples
    --------
    >>> g = face_graph(V, F)                                  # doctest: +SKIP
    >>> g.edges.shape, g.weight.min() > 0                     # doctest: +SKIP
    ((1920, 2), True)
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    pairs, ev = shared_edges(F, len(V))
    tri = V[F]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    area = 0.5 * double_area
    normal = cross / np.where(double_area > 0, double_area, 1.0)[:, None]
    centroid = tri.mean(axis=1)

    fa, fb = pairs[:, 0], pairs[:, 1]
    length = np.linalg.norm(V[ev[:, 1]] - V[ev[:, 0]], axis=1)
    cos_d = np.clip(np.einsum("ij,ij->i", normal[fa], normal[fb]), -1.0, 1.0)
    # Concave when each face's centroid lies above the other's plane (valley); the two
    # tests agree except on degenerate input, so average them for robustness.
    step = centroid[fb] - centroid[fa]
    concave = (np.einsum("ij,ij->i", step, normal[fa]) - np.einsum("ij,ij->i", step, normal[fb])) > 0

    d = np.where(concave, 1.0, float(convex_weight)) * (1.0 - cos_d)
    d_mean = float(d.mean()) if len(d) else 0.0
    scale = np.sqrt(area.sum())
    weight = length / (scale if scale > 0 else 1.0)
    if d_mean > 0:
        weight = weight / (1.0 + d / d_mean)
    return FaceGraph(edges=pairs, length=length, cos_dihedral=cos_d, concave=concave,
                     weight=weight, area=area)
