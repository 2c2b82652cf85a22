"""Shared by the examples/edit_*.py scripts: the cow, a region made in code, before/after pictures.

The mesh is the cow that the pymeshlab wheel ships, so every example runs
right after ``pip install``; the region is a soft geodesic ball around the
cow's nose (no CLIP needed): p = 1 within ``inner`` of the nose along the
surface, falling linearly to 0 at ``outer``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from hl.highlighted_mesh import GRAY, HIGHLIGHT, HighlightedMesh

#: 3/4 front view of the cow (azimuth, elevation), radians.
VIEW = (math.radians(40), math.radians(20))


def cow_path() -> Path:
    """``cow.obj`` from pymeshlab's sample meshes (y up, head towards +z)."""
    import pymeshlab

    return Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "cow.obj"


def geodesic_ball(V: np.ndarray, F: np.ndarray, center: int, inner: float, outer: float) -> np.ndarray:
    """Soft ball on the surface: p (n,) float32, 1 up to ``inner``, 0 beyond ``outer`` (edge-graph distance)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    edges = np.unique(np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    length = np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
    graph = coo_matrix((length, (edges[:, 0], edges[:, 1])), shape=(len(V), len(V)))
    d = dijkstra(graph, directed=False, indices=center)
    return np.clip((outer - d) / (outer - inner), 0.0, 1.0).astype(np.float32)


def cow_with_head_region(inner: float = 0.25, outer: float = 0.4) -> HighlightedMesh:
    """The cow with its head as the region (a saved region made in code, no field)."""
    from hl.mesh import load_mesh

    mesh = load_mesh(cow_path())
    nose = int(np.argmax(mesh.V[:, 2]))
    return HighlightedMesh(mesh.V, mesh.F, geodesic_ball(mesh.V, mesh.F, nose, inner, outer))


def colors(hm: HighlightedMesh, show_triangles: bool = False, seed: int = 0):
    """Render colours: p blended from gray to highlighter yellow.

    With ``show_triangles``, per-face colours with a little brightness
    jitter so that the tessellation (subdivide, remesh, decimate) is visible.

    Returns
    -------
    ("vertex_colors" | "face_colors", (k, 3) float64 in [0, 1])
    """
    if not show_triangles:
        return "vertex_colors", GRAY + hm.p[:, None].astype(np.float64) * (HIGHLIGHT - GRAY)
    p_face = hm.p[hm.F].mean(axis=1).astype(np.float64)
    rgb = GRAY + p_face[:, None] * (HIGHLIGHT - GRAY)
    jitter = np.random.default_rng(seed).uniform(0.82, 1.0, (len(hm.F), 1))
    return "face_colors", np.clip(rgb * jitter, 0, 1)


def render(hm: HighlightedMesh, show_triangles: bool = False, resolution: int = 384, view=VIEW,
           frame=None) -> np.ndarray:
    """One view of ``hm``, (resolution, resolution, 3) uint8.

    ``frame`` (a :class:`~hl.normalize.Normalizer`) fixes the camera frame:
    pass the *before* mesh's so that before and after share one scale.
    """
    from hl.normalize import Normalizer
    from hl.raster import Rasterizer
    from hl.render import render_views

    frame = frame or Normalizer.fit(hm.V)
    kind, rgb = colors(hm, show_triangles)
    rasterizer = Rasterizer(frame.to_unit(hm.V), hm.F)
    return render_views(hm.V, hm.F, views=[view], resolution=resolution, rasterizer=rasterizer,
                        **{kind: rgb})[0]


def frame_of(hm: HighlightedMesh, zoom: float = 0.8):
    """The camera frame of ``hm``, zoomed out a little so that edits that grow it stay in view."""
    from hl.normalize import Normalizer

    fit = Normalizer.fit(hm.V)
    return Normalizer(fit.center, fit.scale * zoom, fit.up)


def save_before_after(path: str | Path, before: HighlightedMesh, after: HighlightedMesh, title: str,
                      show_triangles: bool = False, view=VIEW) -> Path:
    """Write a two-panel PNG: ``before`` | ``after``."""
    frame = frame_of(before)
    return save_panels(path, [("before", render(before, show_triangles, view=view, frame=frame)),
                              (title, render(after, show_triangles, view=view, frame=frame))])


def save_panels(path: str | Path, panels: list[tuple[str, np.ndarray]], columns: int | None = None) -> Path:
    """Titled images side by side (matplotlib), saved atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hl.render import save_figure

    panels = _crop_together(panels)
    columns = columns or len(panels)
    rows = math.ceil(len(panels) / columns)
    figure, axes = plt.subplots(rows, columns, figsize=(2.6 * columns, 2.8 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, (title, image) in zip(axes.ravel(), panels):
        ax.imshow(image)
        ax.set_title(title, fontsize=10)
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)  # e.g. --image docs/images/x.png from an empty folder
    return save_figure(path, figure)


def _crop_together(panels, margin: int = 8):
    """Crop equally sized images to the union of their non-white areas (same scale in every panel)."""
    images = [image for _, image in panels]
    if len({image.shape for image in images}) != 1:
        return panels
    ink = np.any(np.stack([np.any(image < 250, axis=2) for image in images]), axis=0)
    rows, cols = np.flatnonzero(ink.any(axis=1)), np.flatnonzero(ink.any(axis=0))
    if len(rows) == 0:
        return panels
    r0, r1 = max(rows[0] - margin, 0), min(rows[-1] + margin + 1, ink.shape[0])
    c0, c1 = max(cols[0] - margin, 0), min(cols[-1] + margin + 1, ink.shape[1])
    return [(title, image[r0:r1, c0:c1]) for title, image in panels]


def output_folder(description: str) -> Path:
    """Parse ``--out DIR`` (default ``edit_outputs``) and create it."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", default="edit_outputs", help="folder for the results (default %(default)s)")
    folder = Path(parser.parse_args().out)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def summary(name: str, before: HighlightedMesh, after: HighlightedMesh, written) -> None:
    print(f"{name}: {len(before.V)} -> {len(after.V)} vertices, {len(before.F)} -> {len(after.F)} faces, "
          f"region {int(before.mask.sum())} -> {int(after.mask.sum())} vertices")
    for path in written:
        print(f"  wrote {path}")
