"""Pictures for people: multi-view renders of a mesh with colours.

Uses the same rasteriser and head-light shading as the optimisation, so
what you see is what CLIP saw (at any resolution). Figures with titles
(progress, loss) are composed with matplotlib.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .camera import camera_from_view, ring_views
from .normalize import Normalizer
from .raster import Rasterizer

#: Default views of a grid: 4 around the object, slightly from above.
DEFAULT_VIEWS = ring_views(4, elevation=math.radians(20))


def render_views(V: np.ndarray, F: np.ndarray, vertex_colors=None, face_colors=None, views=None,
                 resolution: int = 256, up: str = "y", background=(1.0, 1.0, 1.0),
                 rasterizer: Rasterizer | None = None) -> list[np.ndarray]:
    """Render a coloured mesh from several views.

    Parameters
    ----------
    V : (n, 3) float64, F : (m, 3) int64
        In the mesh's own coordinates (normalised here, ``up`` to +y).
    vertex_colors : (n, 3|4) uint8 or float in [0, 1], optional
        Interpolated across faces.
    face_colors : (m, 3|4) uint8 or float in [0, 1], optional
        One colour per face (wins over vertex colours). Default gray.
    views : (k, 2) float64, optional
        (azimuth, elevation) radians; default 4 views around the object.
    resolution : int

    Returns
    -------
    list of (resolution, resolution, 3) uint8
    """
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    views = DEFAULT_VIEWS if views is None else np.asarray(views, np.float64)
    if rasterizer is None:
        rasterizer = Rasterizer(Normalizer.fit(V, up).to_unit(V), F)
    vc = None if vertex_colors is None else _unit_rgb(vertex_colors)
    fc = None if face_colors is None else _unit_rgb(face_colors)
    gray = np.array([180, 180, 180]) / 255
    images = []
    for azim, elev in views:
        g = rasterizer(camera_from_view(azim, elev), resolution)
        image = np.tile(np.asarray(background, np.float64), (resolution * resolution, 1))
        if fc is not None:
            color = fc[g.fid]
        elif vc is not None:
            color = np.einsum("kj,kjc->kc", g.bary, vc[F[g.fid]])
        else:
            color = np.tile(gray, (len(g.fid), 1))
        image[g.pixels] = color * g.shade[:, None]
        images.append(np.round(np.clip(image, 0, 1) * 255).astype(np.uint8).reshape(resolution, resolution, 3))
    return images


def render_grid(V, F, vertex_colors=None, face_colors=None, n_views: int = 4, resolution: int = 256,
                up: str = "y", views=None, columns: int | None = None) -> np.ndarray:
    """Render ``n_views`` views around the mesh and tile them into one image (H, W, 3) uint8."""
    if views is None:
        views = ring_views(n_views, elevation=math.radians(20))
    images = render_views(V, F, vertex_colors, face_colors, views, resolution, up)
    return tile(images, columns or len(images))


def tile(images: list[np.ndarray], columns: int) -> np.ndarray:
    """Tile equally sized (H, W, 3) images row by row, white padding."""
    rows = math.ceil(len(images) / columns)
    h, w, c = images[0].shape
    grid = np.full((rows * h, columns * w, c), 255, dtype=np.uint8)
    for i, image in enumerate(images):
        r, q = divmod(i, columns)
        grid[r * h:(r + 1) * h, q * w:(q + 1) * w] = image
    return grid


def save_png(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 image as PNG, atomically."""
    from PIL import Image

    path = Path(path)
    with atomic_path(path) as tmp:
        Image.fromarray(np.asarray(image, dtype=np.uint8)).save(tmp, format="PNG")
    return path


def new_figure(figsize: tuple[float, float], dpi: int = 100):
    """A matplotlib ``Figure`` drawn by Agg outside pyplot.

    No GUI window, nothing to close, and matplotlib's global backend is left alone, so
    a notebook keeps showing its own plots inline after hl wrote its pictures.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(figure)
    return figure


def save_figure(path: str | os.PathLike, figure) -> Path:
    """Save a matplotlib figure as PNG atomically (and close it if pyplot made it)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        figure.savefig(tmp, format="png", dpi=100, bbox_inches="tight")
    if getattr(figure.canvas, "manager", None) is not None:  # a pyplot figure
        import matplotlib.pyplot as plt

        plt.close(figure)
    return path


def _unit_rgb(colors) -> np.ndarray:
    colors = np.asarray(colors)
    rgb = colors[:, :3].astype(np.float64)
    return rgb / 255 if np.issubdtype(colors.dtype, np.integer) or rgb.max() > 1 else rgb
