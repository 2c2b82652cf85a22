"""Timings of `style` (each form of STYLED), `compose`, and styled-mesh I/O on a 100k-face mesh.

The mesh is a UV-mapped torus with texture seams (224 x 224 quads = 100,352
triangles, 50,176 vertices); the stylizations are made in code:

* same vertices: vertex colours and a displacement along the normals (Text2Mesh's form);
* another meshing: the same, on its midpoint subdivision (401,408 faces);
* texture space: the input and the style each with a TEX x TEX texture on the same UVs;
* textured remeshing: the subdivision with its UVs and a texture, sampled into vertex colours.

    python benchmarks/bench_style.py                    # medians of 3 runs, 1024² textures
    python benchmarks/bench_style.py --texture 2048 --repeats 5
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import print_table  # noqa: E402


def seamed_torus(n_major: int, n_minor: int):
    """V (n, 3), F (m, 3), uv (t, 2), uv_faces (m, 3): vertices shared around both circles, UVs split at seams."""
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    theta, phi = 2 * np.pi * i / n_major, 2 * np.pi * j / n_minor
    V = np.stack([(1 + 0.35 * np.cos(phi)) * np.cos(theta), 0.35 * np.sin(phi),
                  (1 + 0.35 * np.cos(phi)) * np.sin(theta)], axis=-1).reshape(-1, 3)
    ui, uj = np.meshgrid(np.arange(n_major + 1), np.arange(n_minor + 1), indexing="ij")
    uv = np.stack([0.01 + 0.98 * ui / n_major, 0.01 + 0.98 * uj / n_minor], axis=-1).reshape(-1, 2)
    a, b = i.ravel(), j.ravel()

    def vid(x, y):
        return (x % n_major) * n_minor + (y % n_minor)

    def tid(x, y):
        return x * (n_minor + 1) + y

    F = np.concatenate([np.stack([vid(a, b), vid(a + 1, b), vid(a + 1, b + 1)], 1),
                        np.stack([vid(a, b), vid(a + 1, b + 1), vid(a, b + 1)], 1)])
    T = np.concatenate([np.stack([tid(a, b), tid(a + 1, b), tid(a + 1, b + 1)], 1),
                        np.stack([tid(a, b), tid(a + 1, b + 1), tid(a, b + 1)], 1)])
    return V, F.astype(np.int64), uv, T.astype(np.int64)


def timed(fn, repeats: int) -> tuple[float, float]:
    """(median, min) wall seconds of ``fn()`` over ``repeats`` runs after one warm-up."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--texture", type=int, default=1024, help="texture size in texels per side")
    parser.add_argument("--quads", type=int, default=224, help="torus grid (quads per side; 224: 100,352 faces)")
    parser.add_argument("--only", choices=("style", "io"), default=None, help="run one table only")
    args = parser.parse_args()
    logging.getLogger("edits").setLevel(logging.WARNING)
    logging.getLogger("hl").setLevel(logging.ERROR)

    from edits import Look, compose, style, vertex_normals
    from edits.styled import StyledHighlightedMesh, StyledMesh, load_styled
    from edits.subdivide import subdivision_matrix

    V, F, uv, T = seamed_torus(args.quads, args.quads)
    rng = np.random.default_rng(0)
    N = vertex_normals(V, F)
    p = (V[:, 0] > 0.3).astype(np.float32)
    tex = args.texture
    base_tex = rng.integers(0, 256, (tex, tex, 3), dtype=np.uint8)
    style_tex = rng.integers(0, 256, (tex, tex, 3), dtype=np.uint8)
    hm = StyledHighlightedMesh(V, F, p)
    textured_hm = StyledHighlightedMesh(V, F, p, None, Look(texture=base_tex, uv=uv, uv_faces=T))
    same = StyledMesh(V + 0.005 * rng.random((len(V), 1)) * N, F, Look(vertex_colors=rng.random((len(V), 3))))
    S, F2 = subdivision_matrix(F, len(V), "midpoint")
    S_uv, T2 = subdivision_matrix(T, len(uv), "midpoint")
    V2 = np.asarray(S @ V)
    remeshed = StyledMesh(V2 + 0.005 * rng.random((len(V2), 1)) * vertex_normals(V2, F2), F2,
                          Look(vertex_colors=rng.random((len(V2), 3))))
    textured = StyledMesh(same.V, F, Look(texture=style_tex, uv=uv, uv_faces=T))
    textured_remeshed = StyledMesh(remeshed.V, F2, Look(texture=style_tex, uv=np.asarray(S_uv @ uv), uv_faces=T2))
    labels = (np.arange(len(F)) * 3 // len(F)).astype(np.int64)
    machine = f"{len(V):,} vertices, {len(F):,} faces; textures {tex}²; medians of {args.repeats} runs"

    if args.only in (None, "style"):
        cases = [
            ("1 same vertices", "vertex colours", lambda: style(hm, same)),
            ("1 same vertices, --feather 0.02", "vertex colours", lambda: style(hm, same, feather=0.02)),
            ("2 another meshing", f"vertex colours, {len(F2):,} faces", lambda: style(hm, remeshed)),
            ("3 texture space (shared UVs)", f"{tex}² texture", lambda: style(textured_hm, textured)),
            ("3 textured remeshing -> vertex colours", f"{tex}² texture, {len(F2):,} faces",
             lambda: style(hm, textured_remeshed)),
            ("compose K=3, labels", "3 x vertex colours", lambda: compose(hm, [same, same, same], labels)),
            ("compose K=3, labels, texture space", f"3 x {tex}² texture",
             lambda: compose(textured_hm, [textured] * 3, labels)),
        ]
        rows = []
        for form, what, fn in cases:
            median, best = timed(fn, args.repeats)
            rows.append({"STYLED form": form, "STYLED": what, "median s": median, "min s": best})
        print_table(rows, f"style / compose in memory ({machine})")

    if args.only in (None, "io"):
        out = style(textured_hm, textured)
        plain = style(hm, same)
        rows = []
        with tempfile.TemporaryDirectory() as folder:
            folder = Path(folder)
            for name, mesh in (("textured", out), ("vertex colours", plain)):
                for ext in ("ply", "obj", "glb"):
                    path = folder / f"{name.replace(' ', '_')}.{ext}"
                    w_med, _ = timed(lambda: mesh.save(path), args.repeats)
                    r_med, _ = timed(lambda: load_styled(path), args.repeats)
                    rows.append({"look": name, "format": ext, "write s": w_med, "read s": r_med,
                                 "MB": round(path.stat().st_size / 1e6, 1)})
        print_table(rows, f"styled-mesh files ({machine}; a texture is sampled into vertex colours in PLY)")


if __name__ == "__main__":
    main()
