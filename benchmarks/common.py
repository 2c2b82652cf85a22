"""Shared helpers of the benchmark scripts: generated meshes, labelled meshes, timing, tables."""

from __future__ import annotations

import gzip
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: The labelled meshes of ../shared/data (never committed; scripts that need them say so when absent).
DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "labelled"


def labelled_cases(data: str):
    """(name, mesh path, face labels (m,) int64, id of the part to find) per labelled mesh of ``data``.

    ``data`` is ``"human"`` (PSB Human, benchmark segmentation 0; the part is
    the second largest, the largest being the torso) or ``"airplanes"``
    (the part is the wings, label 1).
    """
    if data == "human":
        human = DATA / "psb" / "Human"
        for mesh in sorted(human.glob("*.off"), key=lambda p: int(p.stem)):
            seg = human / "seg_benchmark_human" / mesh.stem / f"{mesh.stem}_0.seg.gz"
            if seg.exists():
                with gzip.open(seg, "rt") as f:
                    labels = np.array(f.read().split(), dtype=np.int64)
                yield f"PSB Human {mesh.stem}", mesh, labels, int(np.argsort(np.bincount(labels))[-2])
    else:
        planes = DATA / "airplanes"
        for mesh in sorted(planes.glob("*.off"), key=lambda p: int(p.stem[5:])):
            labels = np.loadtxt(planes / f"{mesh.stem}.face_labels.txt", dtype=np.int64)
            yield f"airplane {mesh.stem} wings", mesh, labels, 1


def speed_probe(repeats: int = 20, size: int = 1024) -> float:
    """Seconds for ``repeats`` fp32 products of two (size, size) matrices with torch: how fast the machine is now.

    Printed beside timings so that runs on a machine whose speed drifts (a shared VM: the same
    probe took 0.62 s and 1.1 s within one minute here) can be read against each other.
    """
    import torch

    a = torch.randn(size, size)
    begin = time.perf_counter()
    for _ in range(repeats):
        a @ a
    return time.perf_counter() - begin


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


def timed_command(command: list, env: dict | None = None, cwd=None) -> float:
    """Wall seconds of one command from start to exit; a failing command stops the benchmark with its stderr."""
    start = time.perf_counter()
    done = subprocess.run(command, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if done.returncode != 0:
        sys.exit(f"failed ({done.returncode}): {' '.join(map(str, command))}\n{done.stderr[-2000:]}")
    return time.perf_counter() - start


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
