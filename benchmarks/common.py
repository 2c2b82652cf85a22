"""Shared helpers of the benchmark scripts: generated meshes, timing, tables."""

from __future__ import annotations

import statistics
import time

import numpy as np


def bumpy_sphere(n_faces: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A UV sphere with about ``n_faces`` triangles and smooth random bumps.

    Returns V (n, 3) float64 and F (m, 3) int64.
    """
    import trimesh

    rows = max(4, int(round(np.sqrt(n_faces / 8))))  # uv_sphere: about 8 rows^2 faces
    sphere = trimesh.creation.uv_sphere(radius=1.0, count=[rows, 2 * rows])
    V = np.asarray(sphere.vertices, np.float64)
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(6, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    bumps = sum(0.08 * np.exp(-8 * (1 - V @ d)) for d in directions)
    return V * (1 + bumps)[:, None], np.asarray(sphere.faces, np.int64)


def paired_times(a, b, repeats: int, warmup: int = 2, sync=None) -> tuple[list[float], list[float]]:
    """Wall times of ``a()`` and ``b()`` measured alternately (same machine load for both)."""
    def clock(fn):
        if sync:
            sync()
        start = time.perf_counter()
        fn()
        if sync:
            sync()
        return time.perf_counter() - start

    for _ in range(warmup):
        a(), b()
    pairs = [(clock(a), clock(b)) for _ in range(repeats)]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def print_table(rows: list[dict], title: str = "") -> None:
    """Print rows (dicts with the same keys) as a Markdown table."""
    if title:
        print(f"\n{title}\n")
    keys = list(rows[0])
    cells = [[_fmt(r[k]) for k in keys] for r in rows]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    print("| " + " | ".join(k.ljust(w) for k, w in zip(keys, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for c in cells:
        print("| " + " | ".join(v.ljust(w) for v, w in zip(c, widths)) + " |")


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)
