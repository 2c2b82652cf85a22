#!/usr/bin/env python
"""Speed of the graph cut on a large mesh (target: 5 labels, 1M faces, <= 10 s).

The mesh is pymeshlab's sample cow (shipped with the wheel) subdivided four
times and decimated back to ``--faces`` faces (an irregular, realistic
triangulation). Class probabilities are fields over space, like the
highlighter's: the cow is split into ``--labels`` parts (nearest of K seed
points), each class map is a soft indicator of its part plus smooth random
errors (random Fourier features of position) and optionally per-vertex
flips. Rows:

* ``field``          smooth field errors only (what a neural field gives)
* ``field+flip10``   and 10% of each map's vertices flipped (p -> 1 - p)
* ``field+flip30``   and 30% flipped: a stress case, far noisier than a field

``acc`` columns: share of faces labelled with their true part (argmax, cut).
The true parts here are Euclidean Voronoi cells that ignore the shape, so
the cut, which moves boundaries into creases, can score a little below the
argmax on the noise-free row; the columns only show that the synthetic
problem is sensible and the noise is removed. Segmentation quality is
measured against human labels by ``benchmarks/eval_segmentation.py``.

For each: time to build the face graph, alpha-expansion time, cycles,
moves, energies; with ``gco-wrapper`` installed, its ``cut_general_graph``
on the same energy (time, energy, difference). Then the clean-up's
building blocks: connected components with scipy's csgraph vs networkx,
and :func:`segmentation.merge_small_parts`.

Usage::

    python benchmarks/bench_graphcut.py                  # 1M faces, 5 labels
    python benchmarks/bench_graphcut.py --faces 200000 --scenarios field
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def make_mesh(n_faces: int) -> tuple[np.ndarray, np.ndarray, str]:
    import pymeshlab

    source = Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "cow.obj"
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(source))
    while ms.current_mesh().face_number() < n_faces:
        ms.meshing_surface_subdivision_midpoint(iterations=1, threshold=pymeshlab.PercentageValue(0))
    if ms.current_mesh().face_number() > n_faces:
        ms.meshing_decimation_quadric_edge_collapse(targetfacenum=n_faces, preservetopology=True)
    m = ms.current_mesh()
    return m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64), f"cow ({source.name}, pymeshlab)"


def part_seeds(V: np.ndarray, K: int, seed: int = 0) -> np.ndarray:
    """K vertices whose Voronoi cells (Euclidean) are the true parts."""
    return V[np.random.default_rng(seed).choice(len(V), K, replace=False)]


def make_probabilities(V: np.ndarray, K: int, flip: float, seed: int = 0) -> np.ndarray:
    """(n, K) float32 soft part indicators with smooth errors and optional flips."""
    seeds = part_seeds(V, K, seed)
    rng = np.random.default_rng(seed + 1)
    d = np.linalg.norm(V[:, None, :] - seeds[None], axis=2)           # (n, K)
    scale = float(np.ptp(V, axis=0).max())
    margin = (np.sort(d, axis=1)[:, [1]] - d) / scale                   # > 0 inside part k
    freq = rng.normal(scale=4.0 / scale, size=(3, 24))
    phase = rng.uniform(0, 2 * np.pi, 24)
    noise = np.cos(V @ freq + phase) @ rng.normal(scale=0.35, size=(24, K))
    P = 1.0 / (1.0 + np.exp(-(40.0 * margin + noise)))
    if flip > 0:
        mask = rng.random(P.shape) < flip
        P[mask] = 1.0 - P[mask]
    return P.astype(np.float32)


def run(args) -> int:
    from segmentation import SMOOTHNESS, alpha_expansion, face_graph, merge_small_parts, potts_energy
    from segmentation.cleanup import connected_parts
    from segmentation.unary import data_costs, face_probabilities, normalize_rows

    lam = SMOOTHNESS if args.smoothness is None else args.smoothness
    t = time.perf_counter()
    V, F, name = make_mesh(args.faces)
    print(f"mesh: {name}, {len(V)} vertices, {len(F)} faces (made in {time.perf_counter() - t:.1f} s); "
          f"{args.labels} labels, λ = {lam:g}")
    t = time.perf_counter()
    graph = face_graph(V, F)
    t_graph = time.perf_counter() - t
    print(f"face graph: {graph.n_edges} edges in {t_graph:.2f} s")
    try:
        import gco  # test/benchmark-only extra (pip install gco-wrapper)
    except ImportError:
        gco = None
    if args.no_gco:
        gco = None

    print(f"\n{'scenario':<14}{'faces':>9}{'K':>3}{'graph s':>9}{'expand s':>9}{'cycles':>7}{'moves':>6}"
          f"{'E argmax':>11}{'E after':>11}{'acc argmax':>11}{'acc cut':>8}"
          + (f"{'gco s':>8}{'E gco':>11}{'ΔE %':>8}" if gco else ""))
    centroids = V[F].mean(axis=1)
    seeds = part_seeds(V, args.labels)
    truth = np.argmin(np.linalg.norm(centroids[:, None, :] - seeds[None], axis=2), axis=1)
    last = None
    for scenario in args.scenarios:
        flip = 0.0 if scenario == "field" else int(scenario.split("flip")[1]) / 100
        P = make_probabilities(V, args.labels, flip)
        Q = normalize_rows(face_probabilities(F, P))
        unary = data_costs(Q, graph.area)
        weights = lam * graph.weight
        argmax = np.argmax(Q, axis=1)
        t = time.perf_counter()
        init = merge_small_parts(argmax, graph.edges, graph.length, graph.area, 1e-4)
        if potts_energy(init, unary, graph.edges, weights) >= potts_energy(argmax, unary, graph.edges, weights):
            init = argmax
        result = alpha_expansion(unary, graph.edges, weights, init=init)
        t_expand = time.perf_counter() - t  # includes choosing the start, as segment() does
        e_argmax = potts_energy(argmax, unary, graph.edges, weights)
        line = (f"{scenario:<14}{len(F):>9}{args.labels:>3}{t_graph:>9.2f}{t_expand:>9.2f}{result.cycles:>7}"
                f"{result.moves:>6}{e_argmax:>11.5f}{result.energy_after:>11.5f}"
                f"{np.mean(argmax == truth):>11.3f}{np.mean(result.labels == truth):>8.3f}")
        if gco:
            t = time.perf_counter()
            labels = gco.cut_general_graph(graph.edges.astype(np.int32), weights, unary,
                                           1.0 - np.eye(args.labels), init_labels=argmax.astype(np.int32))
            t_gco = time.perf_counter() - t
            e_gco = potts_energy(labels, unary, graph.edges, weights)
            line += f"{t_gco:>8.2f}{e_gco:>11.5f}{100 * (result.energy_after - e_gco) / e_gco:>+8.3f}"
        print(line, flush=True)
        last = result.labels

    print(f"\nclean-up building blocks on the {len(F)}-face graph (labels of the last scenario):")
    t = time.perf_counter()
    n_parts, _ = connected_parts(last, graph.edges)
    t_cs = time.perf_counter() - t
    print(f"  connected parts, scipy csgraph: {t_cs:.3f} s ({n_parts} parts)")
    if not args.no_networkx:
        import networkx as nx

        t = time.perf_counter()
        same = last[graph.edges[:, 0]] == last[graph.edges[:, 1]]
        G = nx.Graph()
        G.add_nodes_from(range(len(F)))
        G.add_edges_from(map(tuple, graph.edges[same]))
        n_nx = nx.number_connected_components(G)
        print(f"  connected parts, networkx:      {time.perf_counter() - t:.3f} s ({n_nx} parts)")
    for fraction in (1e-3, 1e-2):
        t = time.perf_counter()
        merged = merge_small_parts(last, graph.edges, graph.length, graph.area, fraction)
        print(f"  merge_small_parts(min {fraction:g} of the area): {time.perf_counter() - t:.3f} s "
              f"-> {connected_parts(merged, graph.edges)[0]} parts")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--faces", type=int, default=1_000_000)
    parser.add_argument("--labels", type=int, default=5)
    parser.add_argument("--smoothness", type=float, default=None, help="λ (default: the package's)")
    parser.add_argument("--scenarios", nargs="*", default=["field", "field+flip10", "field+flip30"])
    parser.add_argument("--no-gco", action="store_true", help="skip the gco-wrapper comparison")
    parser.add_argument("--no-networkx", action="store_true", help="skip the networkx timing")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
