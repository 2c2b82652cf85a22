#!/usr/bin/env python
"""Speed and energy of the graph cut on large meshes (target: 1M faces, 5 labels, hard maps: cut <= 10 s).

Two meshes:

* ``--mesh cow``: pymeshlab's sample cow (shipped with the wheel) subdivided
  and decimated back to ``--faces`` faces (an irregular, realistic triangulation);
* ``--mesh sphere``: an icosphere subdivided ``--subdivisions`` times (8: 1,310,720
  faces), the mesh of issue 11.

Class maps are fields over space, like the highlighter's: the surface is split
into ``--labels`` parts (nearest of K seed points), and each map is a soft
indicator of its part, degraded. Scenarios:

* ``field``          smooth field errors only (what a neural field gives)
* ``field+flip10``   and 10% of each map's vertices flipped (p -> 1 - p)
* ``field+flip30``   and 30% flipped: a stress case, far noisier than a field
* ``ties``           hard: over half of each part a rival class is 0.03 below the
  true one, and every vertex carries noise (σ 0.15), so two classes are near-tied
* ``ambiguous``      hard: over large areas every map fades to 0.5 (± a smooth 0.1),
  plus per-vertex noise (σ 0.1)
* ``weak``           hard: no parts at all, every map is 0.5 ± 0.2 of a smooth field,
  plus per-vertex noise (σ 0.1)

The hard ones are where plain alpha-expansion is slow: the decisions are sums of
tiny data differences over large areas, which make long augmenting paths.

For each scenario and solver (``--solvers``): seconds, cycles / moves, energy,
its difference from plain alpha-expansion's, and the share of faces labelled with
their true part (``acc``; the parts are Euclidean Voronoi cells that ignore the
shape, so this only shows that the problem is sensible). Solvers: ``plain``
(:func:`segmentation.alpha_expansion`, the reference), ``multilevel``
(:func:`segmentation.multilevel.multilevel_expansion`, hl-segment's default on large
meshes), ``gco`` (gco-wrapper's ``cut_general_graph``, same energy).

``--stages`` times each stage of ``hl-segment --probabilities`` on the same mesh and
maps (load, validation, unary terms, graph, cut, export, render), in process with
the functions the command calls, then runs the real command and reports its wall
time. With ``--mesh cow``, the clean-up's building blocks are timed too.

Plain alpha-expansion takes minutes on the hard 1.3M-face maps; run one scenario
per call to keep each call short::

    python benchmarks/bench_graphcut.py --mesh sphere --scenarios ties
    python benchmarks/bench_graphcut.py --mesh sphere --scenarios weak --solvers plain multilevel
    python benchmarks/bench_graphcut.py --mesh sphere --scenarios ambiguous --stages --solvers
    python benchmarks/bench_graphcut.py --mesh cow --faces 1000000      # the field / flip rows
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SOFT = ("field", "field+flip10", "field+flip30")
HARD = ("ties", "ambiguous", "weak")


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


def make_sphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray, str]:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64), f"icosphere, {subdivisions} subdivisions"


def part_seeds(V: np.ndarray, K: int, seed: int = 0) -> np.ndarray:
    """K vertices whose Voronoi cells (Euclidean) are the true parts."""
    return V[np.random.default_rng(seed).choice(len(V), K, replace=False)]


def part_margin(X: np.ndarray, V: np.ndarray, K: int, seed: int = 0) -> np.ndarray:
    """(len(X), K): distance of points X to the nearest other seed minus to seed k, over the mesh size.

    > 0 inside part k; the seeds are :func:`part_seeds` of the mesh's vertices V.
    """
    d = np.linalg.norm(X[:, None, :] - part_seeds(V, K, seed)[None], axis=2)
    return (np.sort(d, axis=1)[:, [1]] - d) / float(np.ptp(V, axis=0).max())


def smooth_field(V: np.ndarray, n: int, seed: int, freq: float = 2.0, terms: int = 16) -> np.ndarray:
    """(n_vertices, n) smooth random fields of position (random Fourier features), unit std each."""
    rng = np.random.default_rng(seed)
    scale = float(np.ptp(V, axis=0).max()) / 2
    S = np.cos(V @ rng.normal(scale=freq / scale, size=(3, terms)) + rng.uniform(0, 2 * np.pi, terms)) \
        @ rng.normal(size=(terms, n))
    return S / S.std(axis=0)


def make_probabilities(V: np.ndarray, K: int, scenario: str, seed: int = 0) -> np.ndarray:
    """(n, K) float32 class maps of one scenario (module docstring)."""
    rng = np.random.default_rng(seed + 1)
    if scenario in SOFT:
        flip = int(scenario.split("flip")[1]) / 100 if "flip" in scenario else 0.0
        scale = float(np.ptp(V, axis=0).max())
        freq = rng.normal(scale=4.0 / scale, size=(3, 24))
        noise = np.cos(V @ freq + rng.uniform(0, 2 * np.pi, 24)) @ rng.normal(scale=0.35, size=(24, K))
        P = 1.0 / (1.0 + np.exp(-(40.0 * part_margin(V, V, K, seed) + noise)))
        mask = rng.random(P.shape) < flip
        P[mask] = 1.0 - P[mask]
        return P.astype(np.float32)
    P = 1.0 / (1.0 + np.exp(-10.0 * part_margin(V, V, K, seed)))          # soft parts, 0.5 at their borders
    if scenario == "ties":
        own = np.argmax(P, axis=1)
        rival = (own + 1 + (smooth_field(V, 1, seed + 3)[:, 0] > 0)) % K
        half = np.flatnonzero(smooth_field(V, 1, seed + 4)[:, 0] > 0)
        P[half, rival[half]] = P[half, own[half]] - 0.03
        P += 0.15 * rng.normal(size=P.shape)
    elif scenario == "ambiguous":
        contrast = (np.clip(smooth_field(V, 1, seed + 5, freq=1.5), -1, 1) * 0.5 + 0.5) ** 2  # 0 over large areas
        P = 0.5 + contrast * (P - 0.5) + 0.1 * smooth_field(V, K, seed + 6, freq=3.0) * (1 - contrast)
        P += 0.1 * rng.normal(size=P.shape)
    elif scenario == "weak":
        P = 0.5 + 0.2 * np.tanh(smooth_field(V, K, seed + 12)) + 0.1 * rng.normal(size=P.shape)
    else:
        raise ValueError(f"unknown scenario {scenario!r}")
    return np.clip(P, 0, 1).astype(np.float32)


def solve(solver: str, unary, graph, weights, argmax):
    """(labels, seconds, cycles, moves) of one solver, timed from the argmax (choice of the start included)."""
    from segmentation import alpha_expansion
    from segmentation.multilevel import multilevel_expansion
    from segmentation.segment import start_labels

    t = time.perf_counter()
    if solver == "gco":
        import gco  # test/benchmark-only extra (pip install gco-wrapper)

        labels = gco.cut_general_graph(graph.edges.astype(np.int32), weights, unary, 1.0 - np.eye(unary.shape[1]),
                                       init_labels=argmax.astype(np.int32))
        return np.asarray(labels, np.int64), time.perf_counter() - t, None, None
    init = start_labels(argmax, unary, graph, weights)  # hl-segment's start
    run = alpha_expansion if solver == "plain" else multilevel_expansion
    r = run(unary, graph.edges, weights, init=init)
    return r.labels, time.perf_counter() - t, r.cycles, r.moves


def solver_table(args, V, F, graph, t_graph, lam) -> np.ndarray | None:
    from segmentation import potts_energy
    from segmentation.unary import data_costs, face_probabilities, normalize_rows

    truth = np.argmax(part_margin(V[F].mean(axis=1), V, args.labels), axis=1)   # the part of each face's centroid
    print("\n| scenario | solver | faces | K | graph s | cut s | cycles / moves | energy | ΔE vs plain | acc |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    last = None
    for scenario in args.scenarios:
        P = make_probabilities(V, args.labels, scenario)
        Q = normalize_rows(face_probabilities(F, P))
        unary = data_costs(Q, graph.area)
        weights = lam * graph.weight
        argmax = np.argmax(Q, axis=1)
        e_argmax = potts_energy(argmax, unary, graph.edges, weights)
        print(f"| {scenario} | argmax | {len(F)} | {args.labels} | {t_graph:.2f} | | | {e_argmax:.5f} | | "
              f"{np.mean(argmax == truth):.3f} |", flush=True)
        e_plain = None
        for solver in args.solvers:
            labels, seconds, cycles, moves = solve(solver, unary, graph, weights, argmax)
            energy = potts_energy(labels, unary, graph.edges, weights)
            if solver == "plain":
                e_plain = energy
            delta = f"{100 * (energy - e_plain) / e_plain:+.3f} %" if e_plain else ""
            steps = f"{cycles} / {moves}" if cycles is not None else ""
            print(f"| {scenario} | {solver} | {len(F)} | {args.labels} | {t_graph:.2f} | {seconds:.2f} | {steps} | "
                  f"{energy:.5f} | {delta} | {np.mean(labels == truth):.3f} |", flush=True)
            last = labels
    return last


def stage_table(args, V, F, lam) -> None:
    """Time each stage of hl-segment --probabilities, in process and as the real command."""
    import trimesh

    from hl.mesh import load_mesh, validate_mesh
    from hl.probabilities import load_probabilities
    from segmentation import segment
    from segmentation.export import export_segmentation, render_segmentation

    print("\n| scenario | faces | load s | validation s | unary s | graph s | cut s | export s | render s | "
          "sum s | hl-segment s (wall) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="bench-graphcut-") as tmp:
        mesh_path = Path(tmp) / f"mesh.{args.format}"
        trimesh.Trimesh(V, F, process=False).export(mesh_path)
        for scenario in args.scenarios:
            P = make_probabilities(V, args.labels, scenario)
            npys = []
            for k in range(args.labels):
                npys.append(Path(tmp) / f"class{k}.npy")
                np.save(npys[-1], P[:, k])
            t = {}
            start = time.perf_counter()
            mesh = load_mesh(mesh_path)
            maps = [load_probabilities(p, mesh.n_vertices) for p in npys]
            t["load"] = time.perf_counter() - start
            start = time.perf_counter()
            validate_mesh(mesh.V, mesh.F)           # what load_mesh spent validating
            t["validation"] = time.perf_counter() - start
            t["load"] -= t["validation"]
            seg = segment(mesh.V, mesh.F, maps, names=[f"class{k}" for k in range(args.labels)], smoothness=lam,
                          solver=args.stage_solver)
            t["validation"] += seg.timings["validation"]
            for stage in ("unary", "graph", "cut"):
                t[stage] = seg.timings[stage]
            out = Path(tmp) / f"seg-{scenario}"
            start = time.perf_counter()
            export_segmentation(seg, out, render=False)
            t["export"] = time.perf_counter() - start
            start = time.perf_counter()
            render_segmentation(out / "renders" / "segmentation.png", seg.V, seg.F, seg.labels, seg.names,
                                share=seg.area_share())
            t["render"] = time.perf_counter() - start
            command = [sys.executable, "-m", "segmentation.cli", str(mesh_path), "--probabilities",
                       *map(str, npys), "-o", str(Path(tmp) / f"cli-{scenario}"), "--smoothness", str(lam),
                       "--solver", args.stage_solver]
            start = time.perf_counter()
            subprocess.run(command, check=True, stdout=subprocess.DEVNULL, env={**os.environ, "PYTHONWARNINGS": "ignore"})
            wall = time.perf_counter() - start
            stages = ("load", "validation", "unary", "graph", "cut", "export", "render")
            print(f"| {scenario} ({seg.solver}) | {len(F)} | " + " | ".join(f"{t[s]:.2f}" for s in stages)
                  + f" | {sum(t.values()):.2f} | {wall:.2f} |", flush=True)


def cleanup_table(graph, labels) -> None:
    from segmentation import merge_small_parts
    from segmentation.cleanup import connected_parts

    print(f"\nclean-up building blocks on the {graph.n_faces}-face graph (labels of the last row):")
    t = time.perf_counter()
    n_parts, _ = connected_parts(labels, graph.edges)
    print(f"  connected parts, scipy csgraph: {time.perf_counter() - t:.3f} s ({n_parts} parts)")
    for fraction in (1e-3, 1e-2):
        t = time.perf_counter()
        merged = merge_small_parts(labels, graph.edges, graph.length, graph.area, fraction)
        print(f"  merge_small_parts(min {fraction:g} of the area): {time.perf_counter() - t:.3f} s "
              f"-> {connected_parts(merged, graph.edges)[0]} parts")


def run(args) -> int:
    from segmentation import SMOOTHNESS, face_graph

    lam = SMOOTHNESS if args.smoothness is None else args.smoothness
    t = time.perf_counter()
    V, F, name = make_sphere(args.subdivisions) if args.mesh == "sphere" else make_mesh(args.faces)
    print(f"mesh: {name}, {len(V)} vertices, {len(F)} faces (made in {time.perf_counter() - t:.1f} s); "
          f"{args.labels} labels, λ = {lam:g}; {os.cpu_count()} CPUs")
    if args.solvers:
        t = time.perf_counter()
        graph = face_graph(V, F)
        t_graph = time.perf_counter() - t
        last = solver_table(args, V, F, graph, t_graph, lam)
        if args.mesh == "cow" and last is not None:
            cleanup_table(graph, last)
    if args.stages:
        stage_table(args, V, F, lam)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mesh", choices=("cow", "sphere"), default="sphere")
    parser.add_argument("--faces", type=int, default=1_000_000, help="faces of the cow mesh")
    parser.add_argument("--subdivisions", type=int, default=8, help="of the icosphere (8: 1,310,720 faces)")
    parser.add_argument("--labels", type=int, default=5)
    parser.add_argument("--smoothness", type=float, default=None, help="λ (default: the package's)")
    parser.add_argument("--scenarios", nargs="+", default=list(HARD), choices=SOFT + HARD)
    parser.add_argument("--solvers", nargs="*", default=["plain", "multilevel", "gco"],
                        choices=("plain", "multilevel", "gco"),
                        help="solvers to compare (plain first: the others are compared with it); none: skip")
    parser.add_argument("--stages", action="store_true", help="time each stage of hl-segment (module docstring)")
    parser.add_argument("--stage-solver", choices=("auto", "plain", "multilevel"), default="auto",
                        help="hl-segment's --solver in the stage table")
    parser.add_argument("--format", choices=("ply", "obj"), default="ply", help="mesh file of the stage table")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
