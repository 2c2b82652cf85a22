"""Coarse-to-fine alpha-expansion: the same Potts energy, minimised on a hierarchy of graphs.

Why: on a fine mesh the smoothness term dominates locally (a face's data
cost is its share of the area, its edges' weights are lengths), so labels
are decided by sums of data over large areas. Plain alpha-expansion makes
every such decision with a min cut of the whole fine graph, and
Boykov-Kolmogorov max-flow slows down badly when augmenting paths are long:
on a 1.3M-face sphere with weak, noisy maps its 43 moves take 272 s
(``benchmarks/bench_graphcut.py``).

How (:func:`multilevel_expansion`):

1. **coarsen** (:func:`grow_clusters`, :func:`coarse_problem`). Connected
   clusters of about ``ratio`` nodes grow from random seeds through heavy
   edges only, so the light edges (concave creases) where cuts belong stay
   between clusters. The energy is summed over clusters: a cluster's data
   cost is the sum of its nodes', two clusters are joined by the sum of the
   weights between them, so for a labelling that is constant on clusters
   the coarse energy *equals* the fine one. Repeat until at most
   ``coarsest`` nodes are left.
2. **descend.** Solve the coarsest graph with plain alpha-expansion, then
   level by level project the labels to the finer graph and refine them with
   alpha-expansion on a *band* (:func:`restricted_expansion`): the nodes
   within ``radius`` edges of a label boundary or of a node that would
   rather take another label given its neighbours (so a part too small for
   the coarser level still gets its chance). The other nodes keep their
   labels and enter the band's problem as fixed neighbours, so each
   refinement is exact for the band and never raises the energy; the band
   follows the boundary when it moves (up to four times per level).
3. **calibrate and descend again.** A coarse boundary runs along cluster
   borders and cannot wiggle with the data the way a fine one does, so the
   coarse levels overprice boundaries and would rather drop a large,
   marginal region than keep it. The first descent measures by how much:
   per level, the weight factor ``s`` that makes the level's data plus
   ``s`` times its cut equal the final fine energy. The second descent
   solves every coarse level with its weights times ``s`` (the fine level
   stays exact) and the lower of the two fine energies wins. On the
   benchmark's weak maps this takes the energy from 1.07 % above plain
   alpha-expansion's to 0.12 % above it.

The result is a local minimum of these restricted moves, not the fixed
point of plain alpha-expansion, and it is never worse than the start it is
given (``init``). On the benchmark's hard 1.3M-face maps its energy is within
0.14 % of plain alpha-expansion's in 5-6 s, where plain takes 20-272 s
(``docs/segmentation.md``); graphs of at most ``plain_below`` nodes, and
problems without smoothness, are handed to plain alpha-expansion, so small
problems get exactly its answer.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from .alpha_expansion import ExpansionResult, _check, alpha_expansion, potts_energy

log = logging.getLogger("segmentation")

#: Graphs up to this many nodes go to plain alpha-expansion (it is fast there).
PLAIN_BELOW = 50_000
#: Coarsen until at most this many nodes are left.
COARSEST = 4000
#: Nodes per cluster from one level to the next.
RATIO = 8
#: Band half-width, in edges, around the unsettled nodes.
RADIUS = 4
#: Band refinements per level at most (the band follows a moving boundary).
BAND_ROUNDS = 4


def grow_clusters(n_nodes: int, edges: np.ndarray, weights: np.ndarray, ratio: float, seed: int = 0,
                  strength: float = 0.5) -> np.ndarray:
    """Partition a graph into connected clusters of about ``ratio`` nodes that keep light edges between them.

    Random seeds (one per ``ratio`` nodes) grow breadth first; a node joins
    the cluster of the neighbour it shares its heaviest edge with, and only
    through *strong* edges (at least ``strength`` times the heaviest edge
    at either end). Light edges (concave creases, short edges) therefore
    stay between clusters, where a coarse cut can still use them. Where the
    growth stalls, new seeds are added.

    Parameters
    ----------
    n_nodes : int
    edges : (e, 2) int64
    weights : (e,) float64
    ratio : float
        Mean cluster size, > 1.
    seed : int
    strength : float
        In [0, 1]; 0 grows through every edge.

    Returns
    -------
    (n_nodes,) int64
        Cluster id per node, ``0 .. n_clusters - 1``; every cluster is connected.
    """
    rng = np.random.default_rng(seed)
    heaviest = _incident(n_nodes, edges, weights, np.maximum)
    strong = weights >= strength * np.minimum(heaviest[edges[:, 0]], heaviest[edges[:, 1]])
    order = np.argsort(weights[strong], kind="stable")[::-1]     # heaviest first
    a, b = edges[strong][order, 0], edges[strong][order, 1]
    cluster = np.full(n_nodes, -1, dtype=np.int64)
    n_seeds = max(1, int(round(n_nodes / ratio)))
    cluster[rng.choice(n_nodes, n_seeds, replace=False)] = np.arange(n_seeds)
    next_id = n_seeds
    while True:
        open_ = (cluster[a] < 0) | (cluster[b] < 0)        # edges that can still spread a cluster
        a, b = a[open_], b[open_]
        ca, cb = cluster[a], cluster[b]
        to_b, to_a = (ca >= 0) & (cb < 0), (cb >= 0) & (ca < 0)
        hit = np.flatnonzero(to_b | to_a)                    # heaviest first
        if len(hit):
            target = np.where(to_b[hit], b[hit], a[hit])
            first = np.unique(target, return_index=True)[1]  # each node's heaviest claim
            cluster[target[first]] = np.where(to_b[hit], ca[hit], cb[hit])[first]
            continue
        left = np.flatnonzero(cluster < 0)
        if len(left) == 0:
            break
        extra = rng.choice(left, max(1, int(round(len(left) / ratio))), replace=False)
        cluster[extra] = next_id + np.arange(len(extra))
        next_id += len(extra)
    return cluster


def _incident(n_nodes: int, edges: np.ndarray, weights: np.ndarray, reduce=np.add) -> np.ndarray:
    """Per node, ``reduce`` (np.add or np.maximum) of the weights of its edges; (n_nodes,) float64."""
    if reduce is np.add:
        return (np.bincount(edges[:, 0], weights=weights, minlength=n_nodes)
                + np.bincount(edges[:, 1], weights=weights, minlength=n_nodes))
    ends = np.concatenate([edges[:, 0], edges[:, 1]])
    order = np.argsort(ends, kind="stable")
    ends, values = ends[order], np.concatenate([weights, weights])[order]
    out = np.zeros(n_nodes)
    if len(ends):
        start = np.flatnonzero(np.concatenate([[True], ends[1:] != ends[:-1]]))
        out[ends[start]] = reduce.reduceat(values, start)
    return out


def coarse_problem(cluster: np.ndarray, unary: np.ndarray, edges: np.ndarray, weights: np.ndarray):
    """Sum a Potts energy over clusters.

    Parameters
    ----------
    cluster : (m,) int64
        Cluster id per node, ``0 .. c - 1``.
    unary : (m, K) float64
    edges : (e, 2) int64
    weights : (e,) float64

    Returns
    -------
    unary_c : (c, K) float64
        Summed data costs.
    edges_c : (e', 2) int64
        Cluster pairs joined by at least one edge, ``edges_c[:, 0] < edges_c[:, 1]``.
    weights_c : (e',) float64
        Summed weights of the edges between the two clusters.
    """
    c = int(cluster.max()) + 1
    unary_c = np.stack([np.bincount(cluster, weights=unary[:, k], minlength=c) for k in range(unary.shape[1])],
                       axis=1)
    ca, cb = cluster[edges[:, 0]], cluster[edges[:, 1]]
    cross = ca != cb
    lo, hi = np.minimum(ca[cross], cb[cross]), np.maximum(ca[cross], cb[cross])
    pair, inverse = np.unique(lo * c + hi, return_inverse=True)
    weights_c = np.bincount(inverse.reshape(-1), weights=weights[cross], minlength=len(pair))
    return unary_c, np.stack([pair // c, pair % c], axis=1), weights_c


def unsettled_nodes(labels: np.ndarray, unary: np.ndarray, edges: np.ndarray, incident: np.ndarray) -> np.ndarray:
    """Nodes on a label boundary, and nodes that would lower the energy by changing label alone.

    Parameters
    ----------
    labels : (m,) int64
    unary : (m, K) float64
    edges : (e, 2) int64
    incident : (m,) float64
        Sum of each node's edge weights.

    Returns
    -------
    (m,) bool
    """
    m = len(labels)
    cut = labels[edges[:, 0]] != labels[edges[:, 1]]
    out = np.zeros(m, dtype=bool)
    out[edges[cut, 0]] = True
    out[edges[cut, 1]] = True
    # Away from boundaries every neighbour shares the node's label: another label k costs
    # unary[k] plus all of the node's edge weights.
    own = unary[np.arange(m), labels]
    other = unary.copy()
    other[np.arange(m), labels] = np.inf
    out |= other.min(axis=1) + incident < own
    return out


def _dilate(mask: np.ndarray, adjacency, steps: int) -> np.ndarray:
    for _ in range(steps):
        mask = mask | (adjacency @ mask.astype(np.int8) > 0)
    return mask


def _adjacency(n_nodes: int, edges: np.ndarray):
    from scipy.sparse import coo_matrix

    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    return coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n_nodes, n_nodes)).tocsr()


def restricted_expansion(labels: np.ndarray, free: np.ndarray, unary: np.ndarray, edges: np.ndarray,
                         weights: np.ndarray, max_cycles: int = 20) -> tuple[np.ndarray, ExpansionResult]:
    """Alpha-expansion over the ``free`` nodes only; the others keep their labels.

    An edge from a free node to a fixed one becomes a data cost of the free
    node (its weight, for every label but the fixed neighbour's), so the
    free nodes' problem is exact and the full energy never rises.

    Parameters
    ----------
    labels : (m,) int64
    free : (m,) bool
    unary : (m, K) float64
    edges : (e, 2) int64
    weights : (e,) float64

    Returns
    -------
    labels : (m,) int64
    result : ExpansionResult
        Of the free nodes' problem.
    """
    K = unary.shape[1]
    nodes = np.flatnonzero(free)
    idx = np.full(len(labels), -1, dtype=np.int64)
    idx[nodes] = np.arange(len(nodes))
    fa, fb = free[edges[:, 0]], free[edges[:, 1]]
    one = fa ^ fb
    inner = idx[np.where(fa[one], edges[one, 0], edges[one, 1])]
    outer_label = labels[np.where(fa[one], edges[one, 1], edges[one, 0])]
    w = weights[one]
    sub_unary = unary[nodes] + np.bincount(inner, weights=w, minlength=len(nodes))[:, None]
    sub_unary -= np.bincount(inner * K + outer_label, weights=w, minlength=len(nodes) * K).reshape(-1, K)
    both = fa & fb
    result = alpha_expansion(sub_unary, idx[edges[both]], weights[both], init=labels[nodes], max_cycles=max_cycles)
    out = labels.copy()
    out[nodes] = result.labels
    return out, result


def _descend(levels, clusters, graphs, scales, radius, max_cycles, tally):
    """Solve the coarsest level, then refine level by level; weights of level l times ``scales[l]``.

    ``graphs[l]`` is (adjacency, incident weights) of level l, shared by both descents.
    Returns the finest labels and, per level, (data, cut) of that level's
    refined labels under its exact weights.
    """
    u, e, w = levels[-1]
    result = alpha_expansion(u, e, scales[-1] * w, max_cycles=max_cycles)
    tally(result)
    labels = result.labels
    split = [None] * len(levels)
    split[-1] = _data_and_cut(labels, u, e, w)
    for level in range(len(clusters) - 1, -1, -1):
        u, e, w_exact = levels[level]
        w = scales[level] * w_exact
        labels = labels[clusters[level]]
        adjacency, incident = graphs[level]
        incident = scales[level] * incident
        energy = potts_energy(labels, u, e, w)
        solved = np.zeros(len(u), dtype=bool)
        for _ in range(BAND_ROUNDS):
            band = _dilate(unsettled_nodes(labels, u, e, incident), adjacency, radius)
            if not (band & ~solved).any():     # the boundary stayed where it was already refined
                break
            new, result = restricted_expansion(labels, band, u, e, w, max_cycles)
            tally(result)
            solved |= band
            new_energy = potts_energy(new, u, e, w)
            if not new_energy < energy:
                break
            labels, energy = new, new_energy
        split[level] = _data_and_cut(labels, u, e, w_exact)
    return labels, split


def _data_and_cut(labels, unary, edges, weights) -> tuple[float, float]:
    cut = float(weights[labels[edges[:, 0]] != labels[edges[:, 1]]].sum())
    return float(unary[np.arange(len(labels)), labels].sum()), cut


def multilevel_expansion(unary: np.ndarray, edges: np.ndarray, weights: np.ndarray, init: np.ndarray | None = None,
                         max_cycles: int = 20, plain_below: int = PLAIN_BELOW, coarsest: int = COARSEST,
                         ratio: float = RATIO, radius: int = RADIUS, seed: int = 0) -> ExpansionResult:
    """Minimise a Potts energy coarse-to-fine (module docstring); fast on large graphs.

    Parameters
    ----------
    unary : (m, K) float64
        Data costs.
    edges : (e, 2) int64
    weights : (e,) float64, >= 0
    init : (m,) int64, optional
        Start of plain alpha-expansion when the graph is small (``m <=
        plain_below``). The coarse-to-fine path starts from the coarsest level
        instead and returns ``init`` when that is lower, so the energy never
        rises above the start's. Default: the per-node argmin of ``unary``.
    max_cycles : int
        Per alpha-expansion.
    plain_below : int
        Graphs up to this many nodes are solved by plain
        :func:`~segmentation.alpha_expansion.alpha_expansion` (exactly its result).
    coarsest : int
        Coarsen until at most this many nodes are left.
    ratio : float
        Nodes per cluster from one level to the next.
    radius : int
        Band half-width in edges.
    seed : int
        Of the cluster seeds; the result is deterministic for a given seed.

    Returns
    -------
    ExpansionResult
        ``cycles``, ``moves`` and ``accepted`` summed over every level and band;
        ``energies`` holds the fine energy after each descent.

    Examples
    --------
    >>> r = multilevel_expansion(unary, graph.edges, lam * graph.weight)   # doctest: +SKIP
    >>> r.energy_after <= r.energy_before                                  # doctest: +SKIP
    True
    """
    t0 = time.perf_counter()
    unary, edges, weights, start = _check(unary, edges, weights, init)
    if len(unary) <= plain_below or not weights.any():   # small, or nothing to smooth: plain is exact there
        return alpha_expansion(unary, edges, weights, init=start, max_cycles=max_cycles)
    levels, clusters = [(unary, edges, weights)], []
    while len(levels[-1][0]) > coarsest and len(levels[-1][1]):
        u, e, w = levels[-1]
        cluster = grow_clusters(len(u), e, w, ratio, seed + len(levels))
        if cluster.max() + 1 > 0.8 * len(u):   # barely shrinks (e.g. mostly isolated nodes): stop here
            break
        clusters.append(cluster)
        levels.append(coarse_problem(cluster, u, e, w))

    counts = {"cycles": 0, "moves": 0, "accepted": 0}

    def tally(r: ExpansionResult) -> None:
        counts["cycles"] += r.cycles
        counts["moves"] += r.moves
        counts["accepted"] += r.accepted

    graphs = [(_adjacency(len(u), e), _incident(len(u), e, w)) for u, e, w in levels[:-1]]
    labels, split = _descend(levels, clusters, graphs, [1.0] * len(levels), radius, max_cycles, tally)
    energy = potts_energy(labels, unary, edges, weights)
    energies = [energy]
    if len(levels) > 1:
        # Weight factor per coarse level that makes its data + factor * cut match the fine energy.
        scales = [1.0] + [max((energy - data) / cut, 0.05) if cut > 0 else 1.0 for data, cut in split[1:]]
        again, _ = _descend(levels, clusters, graphs, scales, radius, max_cycles, tally)
        energies.append(potts_energy(again, unary, edges, weights))
        if energies[-1] < energy:
            labels, energy = again, energies[-1]
        log.debug("multilevel: coarse weight factors %s", ", ".join(f"{s:.3f}" for s in scales))
    before = potts_energy(start, unary, edges, weights)
    if before <= energy:   # the start (e.g. a warm start) was already better: never return worse
        labels, energy = start, before
    result = ExpansionResult(labels=labels, energy_before=before, energy_after=energy, energies=energies,
                             seconds=time.perf_counter() - t0, solver="multilevel", **counts)
    log.debug("multilevel alpha-expansion: %d levels (%s nodes), energy %.6g in %.2f s", len(levels),
              " > ".join(str(len(level[0])) for level in levels), energy, result.seconds)
    return result
