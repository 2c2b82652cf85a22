"""How a surface is coloured: per-vertex colours, per-corner colours, or a texture with per-corner UVs.

A :class:`Look` belongs to one mesh (its vertices and faces) and answers the
questions the edits ask: the colour at any surface point (a face and
barycentric coordinates), at each face corner, or at each vertex. Per-corner
UVs (``uv`` + ``uv_faces``, as OBJ stores them) let a vertex on a texture
seam keep one index while its faces see different parts of the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hl.errors import InputError

from .texture import sample_texture


def gray() -> np.ndarray:
    """(3,) float64: the colour of a mesh without colours (hl's render gray)."""
    from hl.highlighted_mesh import GRAY

    return GRAY


@dataclass
class Look:
    """How a mesh's surface is coloured.

    At most one colour source is used, in this order: ``texture`` (with
    ``uv`` and ``uv_faces``), ``corner_colors``, ``vertex_colors``; none
    means hl's gray. ``uv`` may be present without a texture (a UV-mapped
    mesh that has no image).

    Attributes
    ----------
    vertex_colors : (n, 3) float64 in [0, 1], optional
    corner_colors : (m, 3, 3) float64 in [0, 1], optional
        The colour of each face's three corners.
    texture : (H, W, 3) uint8, optional
    uv : (t, 2) float64, optional
        Texture coordinates, v up (OBJ's convention).
    uv_faces : (m, 3) int64, optional
        Index into ``uv`` of each face corner.
    """

    vertex_colors: np.ndarray | None = None
    corner_colors: np.ndarray | None = None
    texture: np.ndarray | None = None
    uv: np.ndarray | None = None
    uv_faces: np.ndarray | None = None

    @property
    def kind(self) -> str:
        """``"texture"``, ``"corner"``, ``"vertex"`` or ``"gray"``."""
        if self.texture is not None:
            return "texture"
        if self.corner_colors is not None:
            return "corner"
        return "vertex" if self.vertex_colors is not None else "gray"

    @property
    def has_uv(self) -> bool:
        return self.uv is not None and self.uv_faces is not None

    def describe(self) -> str:
        """A few words for messages: ``"a 512×512 texture"``, ``"vertex colours"``..."""
        if self.texture is not None:
            return f"a {self.texture.shape[1]}×{self.texture.shape[0]} texture"
        return {"corner": "face colours", "vertex": "vertex colours", "gray": "no colours (gray)"}[self.kind]

    def checked(self, n_vertices: int, n_faces: int, source: str = "look") -> "Look":
        """This look with canonical dtypes, or :class:`InputError` when it does not fit the mesh."""
        def colors(value, shape, what):
            if value is None:
                return None
            value = np.asarray(value, dtype=np.float64)
            if value.shape != shape:
                raise InputError(f"{source}: {what} have shape {value.shape}, expected {shape}")
            if not np.all(np.isfinite(value)) or value.min() < 0 or value.max() > 1:
                raise InputError(f"{source}: {what} must lie in [0, 1]")
            return value

        texture = None
        if self.texture is not None:
            texture = np.asarray(self.texture)
            if texture.ndim != 3 or texture.shape[2] != 3 or texture.dtype != np.uint8 or texture.size == 0:
                raise InputError(f"{source}: a texture must be an (H, W, 3) uint8 image, got {texture.shape} "
                                 f"{texture.dtype}")
            if not self.has_uv:
                raise InputError(f"{source}: a texture needs uv and uv_faces")
        uv = uv_faces = None
        if self.uv is not None or self.uv_faces is not None:
            if not self.has_uv:
                raise InputError(f"{source}: uv and uv_faces go together")
            uv = np.asarray(self.uv, dtype=np.float64)
            uv_faces = np.asarray(self.uv_faces)
            if uv.ndim != 2 or uv.shape[1] != 2 or not np.all(np.isfinite(uv)):
                raise InputError(f"{source}: uv must be finite, of shape (t, 2), got {uv.shape}")
            if uv_faces.shape != (n_faces, 3) or not np.issubdtype(uv_faces.dtype, np.integer):
                raise InputError(f"{source}: uv_faces must be (m, 3) integers for {n_faces} faces, "
                                 f"got {uv_faces.shape} {uv_faces.dtype}")
            if uv_faces.size and (uv_faces.min() < 0 or uv_faces.max() >= len(uv)):
                raise InputError(f"{source}: uv_faces index texture coordinates that do not exist")
            uv_faces = uv_faces.astype(np.int64)
        return Look(colors(self.vertex_colors, (n_vertices, 3), "vertex colours"),
                    colors(self.corner_colors, (n_faces, 3, 3), "corner colours"), texture, uv, uv_faces)

    def corner_uv(self) -> np.ndarray:
        """(m, 3, 2) float64: the UV of each face corner."""
        return self.uv[self.uv_faces]

    def colors_at(self, F: np.ndarray, fid: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Colours at surface points given as faces and barycentric coordinates.

        Parameters
        ----------
        F : (m, 3) int64
            The faces this look belongs to.
        fid : (k,) int64
        bary : (k, 3) float64

        Returns
        -------
        (k, 3) float64 in [0, 1]
            The texture is looked up at the interpolated UV (bilinear), so
            its detail inside a face is kept; colours are interpolated.
        """
        bary = np.asarray(bary, dtype=np.float64)
        if self.texture is not None:
            uv = np.einsum("kj,kjc->kc", bary, self.uv[self.uv_faces[fid]])
            return sample_texture(self.texture, uv)
        if self.corner_colors is not None:
            return np.einsum("kj,kjc->kc", bary, self.corner_colors[fid])
        if self.vertex_colors is not None:
            return np.einsum("kj,kjc->kc", bary, self.vertex_colors[np.asarray(F)[fid]])
        return np.tile(gray(), (len(fid), 1))

    def corner_rgb(self, F: np.ndarray) -> np.ndarray:
        """(m, 3, 3) float64: the colour at each face corner (a texture is sampled at the corner's UV)."""
        m = len(F)
        if self.texture is not None:
            return sample_texture(self.texture, self.corner_uv().reshape(-1, 2)).reshape(m, 3, 3)
        if self.corner_colors is not None:
            return self.corner_colors
        if self.vertex_colors is not None:
            return self.vertex_colors[np.asarray(F)]
        return np.tile(gray(), (m, 3, 1))

    def vertex_rgb(self, F: np.ndarray, n_vertices: int) -> np.ndarray:
        """(n, 3) float64: one colour per vertex (the mean of its corners' where they differ)."""
        if self.kind == "vertex":
            return self.vertex_colors
        if self.kind == "gray":
            return np.tile(gray(), (n_vertices, 1))
        F = np.asarray(F)
        total = np.zeros((n_vertices, 3))
        count = np.zeros(n_vertices)
        np.add.at(total, F.ravel(), self.corner_rgb(F).reshape(-1, 3))
        np.add.at(count, F.ravel(), 1.0)
        unused = count == 0
        total[unused] = gray()
        count[unused] = 1.0
        return total / count[:, None]
