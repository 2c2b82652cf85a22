"""Where a click acts: the clicked vertex and a small geodesic disk around it.

Distances are geodesic along the mesh's edges (Dijkstra on the edge graph,
edge length as weight), so a click on one leg never reaches the other leg
however close the two are in space. Each vertex within ``radius`` of a
click takes the label of its nearest click (so disks of an "in" and an
"out" click split the ground between them), with a weight that falls
linearly from 1 at the click to 0 at the rim: the field must obey the
click itself and is only nudged near the edge of the disk.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ClickTargets:
    """What the click term pulls the field towards.

    Attributes
    ----------
    vertices : (k,) int64
        Constrained vertices (the clicks and their neighbourhoods).
    targets : (k,) float32
        1 for "in", 0 for "out".
    weights : (k,) float32 in (0, 1]
        1 at a clicked vertex, falling linearly to 0 at ``radius``.
    hold : (n,) float32 in [0, 1]
        Per vertex of the mesh, how strongly the field is held where it was:
        0 inside the disks, rising linearly to 1 at twice the radius, 1 beyond.
    """

    vertices: np.ndarray
    targets: np.ndarray
    weights: np.ndarray
    hold: np.ndarray


def edge_graph(V: np.ndarray, F: np.ndarray):
    """(n, n) scipy CSR matrix of edge lengths (each undirected edge once per direction)."""
    from scipy.sparse import coo_matrix

    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    edges = np.sort(edges, axis=1)
    key = np.unique(edges[:, 0] * len(V) + edges[:, 1])  # 1-D keys: much faster than unique(axis=0)
    edges = np.stack(np.divmod(key, len(V)), axis=1)
    length = np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
    length = np.maximum(length, 1e-12)  # a zero weight would read as "no edge" in a sparse matrix
    n = len(V)
    rows, cols = np.concatenate([edges[:, 0], edges[:, 1]]), np.concatenate([edges[:, 1], edges[:, 0]])
    return coo_matrix((np.concatenate([length, length]), (rows, cols)), shape=(n, n)).tocsr()


def click_targets(V: np.ndarray, F: np.ndarray, include: np.ndarray, exclude: np.ndarray,
                  radius: float) -> ClickTargets:
    """Constrained vertices, their labels and weights for some clicks.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    include, exclude : (k,) int64
        Clicked vertex ids, disjoint.
    radius : float
        Geodesic radius of each click's disk as a share of the bounding-box
        diagonal; 0 constrains the clicked vertices only.

    Returns
    -------
    ClickTargets
    """
    from scipy.sparse.csgraph import dijkstra

    clicks = np.concatenate([include, exclude]).astype(np.int64)
    label = np.concatenate([np.ones(len(include)), np.zeros(len(exclude))]).astype(np.float32)
    hold = np.ones(len(V), np.float32)
    limit = radius * float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    if len(clicks) == 0 or limit <= 0:
        hold[clicks] = 0
        return ClickTargets(clicks, label, np.ones(len(clicks), np.float32), hold)
    distance, _, source = dijkstra(edge_graph(V, F), directed=False, indices=clicks, limit=2 * limit,
                                   min_only=True, return_predecessors=True)
    vertices = np.flatnonzero(distance < limit)
    label_of = dict(zip(clicks.tolist(), label.tolist()))
    targets = np.array([label_of[s] for s in source[vertices]], np.float32)
    weights = (1.0 - distance[vertices] / limit).astype(np.float32)
    near = np.isfinite(distance)
    hold[near] = np.clip(distance[near] / limit - 1.0, 0.0, 1.0)
    return ClickTargets(vertices.astype(np.int64), targets, weights, hold)
