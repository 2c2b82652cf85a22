"""Multi-label alpha-expansion (Boykov, Veksler & Zabih 2001) on a general graph.

Minimises the Potts energy

    E(l) = sum_f D[f, l_f]  +  sum_{(f,g) in edges} w_fg [l_f != l_g]

over labellings ``l`` of the nodes. Each *expansion move* for a label alpha
lets every node either keep its label or switch to alpha; the best such
move is one s-t minimum cut (Kolmogorov & Zabih 2004 construction), built
here with PyMaxflow's ``maxflow.Graph`` through its bulk calls
(``add_edges``, ``add_grid_tedges``), because ``maxflow.fastmin`` only
handles grids. A move is kept only when it lowers the energy, so the energy
never increases; the loop stops once every label has been expanded from the
current labelling without gain (a local minimum within a factor 2 of the
global one for Potts).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

log = logging.getLogger("segmentation")


@dataclass
class ExpansionResult:
    """Outcome of :func:`alpha_expansion`.

    Attributes
    ----------
    labels : (m,) int64
    energy_before : float
        Energy of the initial labelling.
    energy_after : float
        Energy of ``labels``.
    cycles : int
        Sweeps over the labels that were started (the last one found no gain).
    moves : int
        Expansion moves computed (one min cut each).
    accepted : int
        Moves that lowered the energy.
    energies : list of float
        Energy after every move, accepted or not (the running minimum).
    seconds : float
        Wall time.
    solver : str
        ``"plain"`` (this module) or ``"multilevel"`` (:mod:`segmentation.multilevel`).
    """

    labels: np.ndarray
    energy_before: float
    energy_after: float
    cycles: int
    moves: int
    accepted: int
    energies: list = field(default_factory=list)
    seconds: float = 0.0
    solver: str = "plain"


def potts_energy(labels: np.ndarray, unary: np.ndarray, edges: np.ndarray, weights: np.ndarray) -> float:
    """Potts energy of a labelling.

    Parameters
    ----------
    labels : (m,) int
    unary : (m, K) float64
        ``unary[f, k]`` cost of giving node f label k.
    edges : (e, 2) int64
    weights : (e,) float64
        Cost of giving the two ends of an edge different labels.

    Returns
    -------
    float
    """
    labels = np.asarray(labels)
    data = unary[np.arange(len(labels)), labels].sum()
    cut = weights[labels[edges[:, 0]] != labels[edges[:, 1]]].sum()
    return float(data + cut)


def _check(unary, edges, weights, init):
    unary = np.ascontiguousarray(unary, dtype=np.float64)
    if unary.ndim != 2 or unary.shape[1] < 1:
        raise ValueError(f"unary must have shape (m, K), got {unary.shape}")
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    weights = np.asarray(weights, dtype=np.float64).reshape(-1)
    if len(weights) != len(edges):
        raise ValueError(f"{len(edges)} edges but {len(weights)} weights")
    if np.any(weights < 0) or not np.all(np.isfinite(weights)) or not np.all(np.isfinite(unary)):
        raise ValueError("weights must be finite and non-negative, unary finite")
    if len(edges) and (edges.min() < 0 or edges.max() >= len(unary)):
        raise ValueError("edges index nodes that do not exist")
    if init is None:
        labels = np.argmin(unary, axis=1).astype(np.int64)
    else:
        labels = np.asarray(init, dtype=np.int64).copy()
        if labels.shape != (len(unary),) or (len(labels) and (labels.min() < 0 or labels.max() >= unary.shape[1])):
            raise ValueError("init must hold one label in [0, K) per node")
    return unary, edges, weights, labels


def expansion_move(labels: np.ndarray, alpha: int, unary: np.ndarray, edges: np.ndarray,
                   weights: np.ndarray) -> np.ndarray:
    """The optimal alpha-expansion of ``labels`` (one s-t min cut).

    Node x = 1 means "switch to alpha". For an edge (p, q) with current labels
    (a, b) the move's pairwise costs are E00 = w[a!=b], E01 = w[a!=alpha],
    E10 = w[b!=alpha], E11 = 0, which are submodular for Potts; they are
    written as ``E00 + (E10-E00) x_p + (E11-E10) x_q + (E01+E10-E00-E11)(1-x_p) x_q``.
    Nodes already labelled alpha cannot change and are left out of the graph:
    their edges become unary terms on the other end.

    Returns
    -------
    (m,) int64
        The new labelling (``labels`` where the move keeps, alpha where it switches).
    """
    import maxflow

    m = len(labels)
    free = labels != alpha
    idx = np.full(m, -1, dtype=np.int64)
    n_free = int(free.sum())
    if n_free == 0:
        return labels.copy()
    idx[free] = np.arange(n_free)

    cost0 = unary[free, labels[free]].copy()  # keep
    cost1 = unary[free, alpha].copy()         # switch

    lp, lq = labels[edges[:, 0]], labels[edges[:, 1]]
    fp, fq = free[edges[:, 0]], free[edges[:, 1]]
    # Edges with one end fixed at alpha: cost w if the free end keeps its label (!= alpha).
    one = fp ^ fq
    if np.any(one):
        free_end = np.where(fp[one], edges[one, 0], edges[one, 1])
        cost0 += np.bincount(idx[free_end], weights=weights[one], minlength=n_free)
    # Edges with both ends free.
    both = fp & fq
    p, q, w = idx[edges[both, 0]], idx[edges[both, 1]], weights[both]
    e00 = w * (lp[both] != lq[both])
    e01 = w  # a != alpha since p is free
    e10 = w  # b != alpha since q is free
    cost1 += np.bincount(p, weights=e10 - e00, minlength=n_free)
    cost1 -= np.bincount(q, weights=e10, minlength=n_free)
    cap = e01 + e10 - e00                     # >= 0 (triangle inequality of Potts)

    low = np.minimum(cost0, cost1)            # shift so both terminal capacities are >= 0
    g = maxflow.Graph[float](n_free, int(both.sum()))
    nodes = g.add_nodes(n_free)
    if len(p):
        g.add_edges(p.astype(np.int32), q.astype(np.int32), cap, np.zeros_like(cap))
    # A node in the sink segment (x = 1) pays its source capacity.
    g.add_grid_tedges(nodes, cost1 - low, cost0 - low)
    g.maxflow()
    switch = g.get_grid_segments(nodes)
    new = labels.copy()
    new[np.flatnonzero(free)[switch]] = alpha
    return new


def locality_order(n_nodes: int, edges: np.ndarray) -> np.ndarray:
    """A node order that keeps graph neighbours close in memory (reverse Cuthill-McKee).

    The max-flow's search trees walk neighbour lists, so their speed depends on
    how the nodes are numbered: on a 1M-face mesh whose faces were shuffled,
    expansion takes 10.6 s in file order and 5.5 s in this order (on an already
    well-ordered file the two are alike). Returns ``perm`` with new node
    i = old ``perm[i]``.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    ones = np.ones(len(edges), dtype=np.int8)
    graph = coo_matrix((np.r_[ones, ones], (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])),
                       shape=(n_nodes, n_nodes)).tocsr()
    return reverse_cuthill_mckee(graph, symmetric_mode=True).astype(np.int64)


def alpha_expansion(unary: np.ndarray, edges: np.ndarray, weights: np.ndarray, init: np.ndarray | None = None,
                    max_cycles: int = 20, rtol: float = 1e-9,
                    callback: Callable[[int, int, float], None] | None = None,
                    reorder: bool | None = None) -> ExpansionResult:
    """Minimise a Potts energy on a general graph by alpha-expansion.

    Parameters
    ----------
    unary : (m, K) float64
        Data costs.
    edges : (e, 2) int64
        Node pairs.
    weights : (e,) float64, >= 0
        Potts weight of each edge (cost of a label change across it).
    init : (m,) int64, optional
        Starting labelling; default the per-node ``argmin`` of ``unary``.
    max_cycles : int
        Upper bound on sweeps over the labels.
    rtol : float
        A move must lower the energy by more than ``rtol * |E|`` to count.
    callback : callable, optional
        ``callback(cycle, alpha, energy)`` after every move.
    reorder : bool, optional
        Renumber nodes for memory locality first (:func:`locality_order`);
        default: for graphs of more than 50 000 nodes. Same result, faster.

    Returns
    -------
    ExpansionResult

    Examples
    --------
    >>> r = alpha_expansion(unary, graph.edges, lam * graph.weight)   # doctest: +SKIP
    >>> r.energy_after <= r.energy_before                             # doctest: +SKIP
    True
    """
    t0 = time.perf_counter()
    unary, edges, weights, labels = _check(unary, edges, weights, init)
    if reorder is None:
        reorder = len(unary) > 50_000
    perm = None
    if reorder and len(edges):
        perm = locality_order(len(unary), edges)
        inverse = np.empty_like(perm)
        inverse[perm] = np.arange(len(perm))
        unary, edges, labels = unary[perm], inverse[edges], labels[perm]
    K = unary.shape[1]
    energy = potts_energy(labels, unary, edges, weights)
    before = energy
    energies = []
    moves = accepted = cycles = 0
    since_gain = 0  # consecutive moves without gain
    # Once a move for alpha was accepted the labelling is optimal for alpha-moves (any
    # alpha-expansion of it is one of the previous labelling too), so K - 1 failures
    # after a gain, or K from the start, mean no label can improve it.
    while cycles < max_cycles:
        cycles += 1
        done = False
        for alpha in range(K):
            new = expansion_move(labels, alpha, unary, edges, weights)
            moves += 1
            new_energy = potts_energy(new, unary, edges, weights)
            if new_energy < energy - rtol * max(abs(energy), 1e-300):
                labels, energy = new, new_energy
                accepted += 1
                since_gain = 0
            else:
                since_gain += 1
            energies.append(energy)
            if callback is not None:
                callback(cycles, alpha, energy)
            if since_gain >= (K - 1 if accepted else K):
                done = True
                break
        if done:
            break
    if perm is not None:
        original = np.empty_like(labels)
        original[perm] = labels
        labels = original
    result = ExpansionResult(labels=labels, energy_before=before, energy_after=energy, cycles=cycles,
                             moves=moves, accepted=accepted, energies=energies,
                             seconds=time.perf_counter() - t0)
    log.debug("alpha-expansion: energy %.6g -> %.6g in %d cycles (%d moves, %.2f s)",
              before, energy, cycles, moves, result.seconds)
    return result
