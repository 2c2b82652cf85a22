"""Per-vertex colours of the three display modes, and the glTF mesh that carries them to the page.

* ``mask``: highlighter yellow where ``p >= threshold``, gray elsewhere (as ``highlight.ply``);
* ``blend``: ``p*H + (1-p)*G``, what the guidance saw during the optimisation;
* ``colormap``: viridis of ``p`` (0 dark blue, 1 yellow), to read values.

viser draws per-vertex colours only from a glTF (GLB) mesh, so :func:`mesh_glb` writes one with
trimesh. glTF vertex colours are linear RGB; the sRGB colours here are converted so that the page
shows the same yellow and gray as ``hl render``.
"""

from __future__ import annotations

import numpy as np

from ..highlighted_mesh import GRAY, HIGHLIGHT

MODES = ("mask", "blend", "colormap")
#: Labels of the modes in the viewer's dropdown.
MODE_LABELS = {"mask": "mask at threshold", "blend": "blend (what the guidance saw)", "colormap": "colormap of p"}


def vertex_colors(p: np.ndarray, mode: str = "mask", threshold: float = 0.5) -> np.ndarray:
    """sRGB colours (n, 3) uint8 of probabilities ``p`` (n,) float in [0, 1], in display ``mode``."""
    if mode not in MODES:
        raise ValueError(f"unknown colour mode {mode!r}")
    p = np.asarray(p, np.float64)
    if mode == "mask":
        rgb = np.where((p >= threshold)[:, None], HIGHLIGHT, GRAY)
    elif mode == "blend":
        rgb = GRAY + p[:, None] * (HIGHLIGHT - GRAY)
    else:
        from matplotlib import colormaps

        rgb = colormaps["viridis"](p)[:, :3]
    return np.round(rgb * 255).astype(np.uint8)


def gray(n: int) -> np.ndarray:
    """(n, 3) uint8 of the base gray."""
    return np.tile(np.round(GRAY * 255).astype(np.uint8), (n, 1))


def srgb_to_linear(rgb: np.ndarray) -> np.ndarray:
    """sRGB (k, 3) uint8 -> linear RGB (k, 3) uint8 (the IEC 61966-2-1 transfer curve)."""
    c = np.asarray(rgb, np.float64) / 255
    linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return np.round(linear * 255).astype(np.uint8)


def mesh_glb(V: np.ndarray, F: np.ndarray, colors: np.ndarray) -> bytes:
    """A GLB of the mesh with smooth normals and sRGB vertex colours (n, 3) uint8 (matte, double-sided)."""
    import trimesh
    from trimesh.exchange.gltf import export_glb

    mesh = trimesh.Trimesh(np.asarray(V, np.float64), np.asarray(F, np.int64), process=False)
    material = trimesh.visual.material.PBRMaterial(baseColorFactor=[255, 255, 255, 255], metallicFactor=0.0,
                                                   roughnessFactor=0.85, doubleSided=True)
    mesh.visual = trimesh.visual.TextureVisuals(material=material)
    linear = srgb_to_linear(colors)
    mesh.visual.vertex_attributes["color"] = np.concatenate([linear, np.full((len(linear), 1), 255, np.uint8)], 1)
    return export_glb(trimesh.Scene(mesh), include_normals=True)
