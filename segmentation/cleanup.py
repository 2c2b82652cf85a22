"""Clean-up of a labelling: merge small connected parts into their best neighbour.

A *part* is a connected set of faces with one label (faces connected through
shared edges). Parts smaller than ``min_fraction`` of the surface area are
relabelled with the label of the neighbouring part they share the longest
boundary with. Everything is vectorised with ``scipy.sparse.csgraph``
(``benchmarks/bench_graphcut.py`` measures it against networkx): each round
finds all parts at once and merges every small one; rounds repeat until no
small part is left or nothing can change.
"""

from __future__ import annotations

import numpy as np


def connected_parts(labels: np.ndarray, edges: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of equally labelled faces.

    Parameters
    ----------
    labels : (m,) int64
    edges : (e, 2) int64
        Face adjacency.

    Returns
    -------
    n_parts : int
    part : (m,) int64
        Part id of every face.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = len(labels)
    same = labels[edges[:, 0]] == labels[edges[:, 1]]
    e = edges[same]
    graph = coo_matrix((np.ones(len(e), dtype=np.int8), (e[:, 0], e[:, 1])), shape=(m, m))
    n, part = connected_components(graph, directed=False)
    return int(n), part.astype(np.int64)


def merge_small_parts(labels: np.ndarray, edges: np.ndarray, boundary: np.ndarray, area: np.ndarray,
                      min_fraction: float, max_rounds: int = 50) -> np.ndarray:
    """Relabel parts smaller than ``min_fraction`` of the total area.

    Parameters
    ----------
    labels : (m,) int64
    edges : (e, 2) int64
        Face adjacency.
    boundary : (e,) float64
        Length (or weight) of each shared edge; a small part joins the
        neighbouring part with the largest total.
    area : (m,) float64
        Face areas.
    min_fraction : float
        Parts with area below ``min_fraction * area.sum()`` are merged.
        A part with no neighbour (a whole small connected piece of the mesh)
        keeps its label.
    max_rounds : int

    Returns
    -------
    (m,) int64
        New labels (a copy).

    Notes
    -----
    A small part prefers a neighbour that is not small; two small parts that
    only touch each other merge into the larger one (ties by part id), so a
    round never swaps labels back and forth.
    """
    labels = np.asarray(labels, dtype=np.int64).copy()
    if min_fraction <= 0 or len(edges) == 0:
        return labels
    area = np.asarray(area, dtype=np.float64)
    threshold = float(min_fraction) * area.sum()
    for _ in range(max_rounds):
        n_parts, part = connected_parts(labels, edges)
        part_area = np.bincount(part, weights=area, minlength=n_parts)
        small = part_area < threshold
        if not small.any():
            break
        pa, pb = part[edges[:, 0]], part[edges[:, 1]]
        cross = pa != pb
        # Both directions: (part, neighbour part, boundary), summed per pair.
        src = np.r_[pa[cross], pb[cross]]
        dst = np.r_[pb[cross], pa[cross]]
        w = np.r_[boundary[cross], boundary[cross]]
        keep = small[src]
        src, dst, w = src[keep], dst[keep], w[keep]
        # A small part may join a large part, or a small part that ranks above it.
        rank_src = np.lexsort((np.arange(n_parts), part_area))  # ascending (area, id)
        order = np.empty(n_parts, dtype=np.int64)
        order[rank_src] = np.arange(n_parts)
        allowed = ~small[dst] | (order[dst] > order[src])
        src, dst, w = src[allowed], dst[allowed], w[allowed]
        if len(src) == 0:
            break
        key = src * n_parts + dst
        ukey, inv = np.unique(key, return_inverse=True)
        total = np.bincount(inv, weights=w)
        usrc, udst = ukey // n_parts, ukey % n_parts
        # Best target per small part: prefer large neighbours, then longest boundary.
        pref = np.lexsort((-total, small[udst], usrc))
        first = np.r_[True, usrc[pref][1:] != usrc[pref][:-1]]
        chosen_src, chosen_dst = usrc[pref][first], udst[pref][first]
        part_label = np.zeros(n_parts, dtype=np.int64)
        part_label[part] = labels
        new_part_label = part_label.copy()
        new_part_label[chosen_src] = part_label[chosen_dst]
        new_labels = new_part_label[part]
        if np.array_equal(new_labels, labels):
            break
        labels = new_labels
    return labels
