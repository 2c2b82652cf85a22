"""The surface a click spreads over: the mesh's edge graph, its edge lengths, and its creases.

Two weights per edge, both as scipy CSR matrices for Dijkstra:

- ``lengths``: the edge's length (geodesic distance along edges);
- ``costs``: the length, grown where the path crosses a crease, most at
  concave ones, so that a spread that follows the cheapest paths stops at
  part boundaries, which on most shapes run along concave folds (the minima
  rule of part perception: a finger meets the hand, a wing meets the
  fuselage, in a concave crease).

A crease is a line of edges, and a path along edges crosses it at one of
its vertices, so the crease sits on vertices: each edge *bends* by its
dihedral angle (between its two faces' normals) beyond what the mesh's
ordinary edges bend, as a share of 90 degrees, a fifth of that when the fold
is convex; each vertex's *crease strength* is the largest bend of its
edges; and an edge costs its length times one plus ``CREASE_WEIGHT`` times
the mean strength of its two ends::

    bend(e)     = max(0, angle(e) - ordinary) / 90 deg   (x CONVEX_SHARE if convex)
    ordinary    = max(5 deg, ORDINARY * median angle of the mesh's edges)
    cost(i, j)  = |V_i - V_j| * (1 + CREASE_WEIGHT * (s_i + s_j) / 2)

"Ordinary" is relative to the mesh, because meshes differ: on PSB's human
scans the median edge bends 6 degrees and part boundaries 11-17 (88% of
them concave), on an L-PSB airplane 2.5 and 6. Crossing a 90 degree concave
fold costs about ``CREASE_WEIGHT`` edge lengths more than crossing flat
ground; a smooth surface, nothing.

The face adjacency, dihedral angles and convexity come from trimesh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: How much a crease of strength 1 (a 90 degree concave fold) multiplies the cost of its edges, minus one.
CREASE_WEIGHT = 10.0
#: Bends up to this many times the median dihedral angle of the mesh are its ordinary texture, no crease.
ORDINARY = 3.0
#: ... and at least this (radians).
MIN_ORDINARY = math.radians(5)
#: Convex folds (a cube's edges, a wing's leading edge) separate parts less often: their share of a
#: concave fold's strength (Katz and Tal's angular distance weighs convex angles 0.1 to 0.2).
CONVEX_SHARE = 0.2


@dataclass
class SurfaceGraph:
    """A mesh's edge graph with lengths and crease-grown costs.

    Attributes
    ----------
    n : int
        Vertices.
    edges : (e, 2) int64
        Each undirected edge once, ``edges[:, 0] < edges[:, 1]``.
    length : (e,) float64
        Edge lengths (at least 1e-12: a zero weight would read as "no edge").
    bend : (e,) float64 in [0, 2]
        Bend of each edge beyond the mesh's ordinary ones (see the module text; 0 on a boundary).
    strength : (n,) float64 in [0, 2]
        Crease strength of each vertex: the largest bend of its edges.
    lengths, costs : (n, n) scipy.sparse.csr_matrix
        ``length`` and ``length * (1 + CREASE_WEIGHT * (strength_i + strength_j) / 2)``, both
        directions.
    diagonal : float
        Length of the mesh's bounding-box diagonal.
    """

    n: int
    edges: np.ndarray
    length: np.ndarray
    bend: np.ndarray
    strength: np.ndarray
    lengths: object
    costs: object
    diagonal: float


def mesh_edges(F: np.ndarray, n: int) -> np.ndarray:
    """(e, 2) int64: each undirected edge of the faces once, smaller id first."""
    edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1).astype(np.int64)
    key = np.unique(edges[:, 0] * n + edges[:, 1])  # 1-D keys: much faster than unique(axis=0)
    return np.stack(np.divmod(key, n), axis=1)


def _symmetric(edges: np.ndarray, weight: np.ndarray, n: int):
    from scipy.sparse import coo_matrix

    rows, cols = np.concatenate([edges[:, 0], edges[:, 1]]), np.concatenate([edges[:, 1], edges[:, 0]])
    return coo_matrix((np.concatenate([weight, weight]), (rows, cols)), shape=(n, n)).tocsr()


def edge_graph(V: np.ndarray, F: np.ndarray):
    """(n, n) scipy CSR matrix of edge lengths (each undirected edge once per direction)."""
    edges = mesh_edges(F, len(V))
    return _symmetric(edges, np.maximum(np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1), 1e-12), len(V))


def edge_bends(V: np.ndarray, F: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(e,) float64: bend of each edge beyond the mesh's ordinary ones, as a share of 90 degrees.

    An edge shared by more than two faces takes its largest bend; a boundary edge bends 0.
    """
    import trimesh

    mesh = trimesh.Trimesh(V, F, process=False, validate=False)
    bend = np.zeros(len(edges))
    if len(F) < 2:
        return bend
    pairs = np.sort(np.asarray(mesh.face_adjacency_edges, np.int64), axis=1)
    angle = np.nan_to_num(np.asarray(mesh.face_adjacency_angles, np.float64))  # degenerate faces: no normal
    ordinary = max(MIN_ORDINARY, ORDINARY * float(np.median(angle)))
    value = np.maximum(angle - ordinary, 0.0) / (math.pi / 2) * np.where(mesh.face_adjacency_convex, CONVEX_SHARE, 1.0)
    n = len(V)
    where = np.searchsorted(edges[:, 0] * n + edges[:, 1], pairs[:, 0] * n + pairs[:, 1])
    np.maximum.at(bend, where, value)
    return bend


def surface_graph(V: np.ndarray, F: np.ndarray) -> SurfaceGraph:
    """The :class:`SurfaceGraph` of a mesh.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    """
    n = len(V)
    edges = mesh_edges(F, n)
    length = np.maximum(np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1), 1e-12)
    bend = edge_bends(V, F, edges)
    strength = np.zeros(n)
    np.maximum.at(strength, edges[:, 0], bend)
    np.maximum.at(strength, edges[:, 1], bend)
    diagonal = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) if n else 0.0
    cost = length * (1.0 + CREASE_WEIGHT * 0.5 * (strength[edges[:, 0]] + strength[edges[:, 1]]))
    return SurfaceGraph(n, edges, length, bend, strength, _symmetric(edges, length, n), _symmetric(edges, cost, n),
                        diagonal)
