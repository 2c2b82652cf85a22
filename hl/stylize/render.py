"""Rendering the displaced, coloured mesh: ray casting without gradient, deferred shading with it.

The geometry changes every iteration (``V' = V + d n``), so the highlighter's
bank of pre-rasterised views does not apply. Each iteration:

1. **ray cast** (no gradient): the sampled views are cast against an Embree
   scene of the displaced mesh (``hl.raster.Rasterizer``; the torch z-buffer
   is the reference), giving per covered pixel the face it sees and the
   barycentrics of the hit. The scene is rebuilt from the current
   displacement every ``raster_every`` iterations (embreex has no refit, so
   a rebuild is a new scene);
2. **deferred shading** (differentiable, torch): per pixel, the colour is the
   barycentric mix of the hit face's vertex colours, and the shade is
   ``ambient + diffuse * |n . l|`` with ``n`` the normal of the hit face
   *of the current displaced positions* and ``l`` a camera-fixed light off
   the view axis (``render.light``; (0, 0) gives hl's head light, ``l`` = the
   ray), so gradients reach the colours and, through the positions, the
   displacement.

What is differentiated: pixel colours w.r.t. vertex colours, and shading
w.r.t. vertex positions (hence displacement) of the faces seen. What is not:
which face a pixel sees (visibility, silhouettes, occlusion) and where on the
face it lands (barycentrics), as with nvdiffrast without its antialias pass.
Silhouettes still move with the displacement: they come from the ray cast of
the displaced mesh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..camera import camera_from_view
from ..raster import Rasterizer
from .config import StyleRenderConfig


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3) float64 of ``V`` (n, 3), ``F`` (m, 3); zero where undefined.

    Each face adds its (unnormalised) cross product to its three vertices,
    so larger faces weigh more; a vertex on no face, or whose faces cancel,
    gets a zero normal and is never displaced.
    """
    V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
    cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    corners = F.reshape(-1)  # bincount sums per vertex (np.add.at is ~20x slower on a million faces)
    normals = np.stack([np.bincount(corners, weights=np.repeat(cross[:, c], 3), minlength=len(V))
                        for c in range(3)], axis=1)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.where(length > 1e-300, normals / np.where(length > 1e-300, length, 1.0), 0.0)


@dataclass
class ViewHits:
    """What one view sees of the displaced mesh (as last ray cast).

    Attributes
    ----------
    angles : (2,) float64
        Azimuth and elevation, radians.
    pixels : (k,) int64 tensor
        Covered pixels, row-major.
    fid : (k,) int64 tensor
        Face each pixel sees.
    faces : (k, 3) int64 tensor
        Vertex ids of the face each pixel sees.
    bary : (k, 3) float32 tensor
        Barycentric coordinates of the hit.
    rays : (k, 3) float32 tensor
        Unit ray directions (or, with a light off the view axis, the light's direction).
    """

    angles: np.ndarray
    pixels: torch.Tensor
    fid: torch.Tensor
    faces: torch.Tensor
    bary: torch.Tensor
    rays: torch.Tensor


class DisplacedRenderer:
    """Renders ``V + d * normals`` with per-vertex colours, for any displacement ``d``.

    Parameters
    ----------
    V : (n, 3) float64
        Vertices in the normalised frame.
    F : (m, 3) int64
    normals : (n, 3) float64
        Unit vertex normals of ``V`` (the direction of the displacement).
    render : StyleRenderConfig
    device : torch.device
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, normals: np.ndarray, render: StyleRenderConfig,
                 device: torch.device):
        self.V, self.F, self.normals = np.asarray(V, np.float64), np.asarray(F, np.int64), np.asarray(normals)
        self.render, self.device = render, device
        self.V_t = torch.as_tensor(self.V, dtype=torch.float32, device=device)
        self.N_t = torch.as_tensor(self.normals, dtype=torch.float32, device=device)
        self.background = torch.tensor(render.background, dtype=torch.float32, device=device)
        self.rasterizer: Rasterizer | None = None
        #: (n,) float32: the displacement the current scene was built from (None before the first build).
        self.scene_displacement: np.ndarray | None = None

    def positions(self, displacement: torch.Tensor) -> torch.Tensor:
        """Displaced vertices (n, 3) float32, differentiable in ``displacement`` (n,)."""
        return self.V_t + displacement[:, None] * self.N_t

    def build_scene(self, displacement: np.ndarray) -> None:
        """Rebuild the ray-casting scene for the vertices displaced by ``displacement`` (n,) float32."""
        displacement = np.asarray(displacement, np.float32)
        P = self.V + displacement.astype(np.float64)[:, None] * self.normals
        self.rasterizer = Rasterizer(P, self.F, self.render.backend, self.render.ambient, self.render.diffuse)
        self.scene_displacement = displacement.copy()

    def cast(self, angles) -> list[ViewHits]:
        """Ray cast the views ``angles`` ((B, 2) azimuth, elevation) against the current scene."""
        if self.rasterizer is None:
            raise RuntimeError("build_scene() first")
        r = self.render
        hits = []
        for azim, elev in np.asarray(angles, np.float64).reshape(-1, 2):
            camera = camera_from_view(float(azim), float(elev), r.radius, r.fov)
            g = self.rasterizer(camera, r.resolution)
            rays = np.broadcast_to(self.light_direction(camera), (len(g.pixels), 3)) if any(r.light) else \
                camera.ray_directions(r.resolution)[g.pixels]

            def t(a, dtype):
                return torch.as_tensor(np.ascontiguousarray(a), dtype=dtype, device=self.device)

            hits.append(ViewHits(np.array([azim, elev]), t(g.pixels, torch.int64), t(g.fid, torch.int64),
                                 t(self.F[g.fid], torch.int64),
                                 t(g.bary, torch.float32), t(rays, torch.float32)))
        return hits

    def light_direction(self, camera) -> np.ndarray:
        """Unit direction (3,) of the camera-fixed light: ``render.light`` angles to the right and up of the view."""
        right, up = self.render.light
        d = (math.cos(up) * math.cos(right) * camera.forward + math.cos(up) * math.sin(right) * camera.right
             + math.sin(up) * camera.up)
        return d / np.linalg.norm(d)

    def shade(self, hits: list[ViewHits], positions: torch.Tensor) -> torch.Tensor:
        """Per covered pixel of all views (K,) float32: the shade of the displaced face it sees."""
        faces = torch.cat([h.faces for h in hits])
        rays = torch.cat([h.rays for h in hits])
        tri = positions.index_select(0, faces.reshape(-1)).view(-1, 3, 3)
        normal = torch.nn.functional.normalize(torch.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], dim=1),
                                               dim=1)
        return self.render.ambient + self.render.diffuse * (normal * rays).sum(dim=1).abs()

    def colors(self, hits: list[ViewHits], vertex_colors: torch.Tensor) -> torch.Tensor:
        """Per covered pixel of all views (K, 3): the barycentric mix of its face's vertex colours (n, 3)."""
        faces = torch.cat([h.faces for h in hits])
        bary = torch.cat([h.bary for h in hits])
        corner = vertex_colors.index_select(0, faces.reshape(-1)).view(-1, 3, vertex_colors.shape[1])
        return (corner * bary[:, :, None]).sum(dim=1)

    def compose(self, hits: list[ViewHits], pixel_values: torch.Tensor) -> torch.Tensor:
        """Images (B, 3, R, R) from covered-pixel colours (K, 3) of all views, ``background`` elsewhere."""
        b, n, size = len(hits), self.render.resolution ** 2, self.render.resolution
        where = torch.cat([h.pixels + i * n for i, h in enumerate(hits)])
        planes = self.background[:, None].expand(3, b * n).contiguous().index_copy_(1, where, pixel_values.T)
        return planes.view(3, b, size, size).transpose(0, 1).contiguous()

    def images(self, hits: list[ViewHits], displacement: torch.Tensor, vertex_colors: torch.Tensor | None,
               gray: bool, detach_shading: bool = False) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Coloured renders (with ``vertex_colors`` (n, 3)) and gray renders (``gray``) of the displaced mesh.

        ``detach_shading``: the coloured renders' gradient reaches the colours only (the gray renders'
        still reaches the displacement), so colour and relief are fitted from separate terms.

        Returns
        -------
        colored, gray : (B, 3, R, R) float32 or None
            None where not asked for.
        """
        shade = self.shade(hits, self.positions(displacement))
        colored = None
        if vertex_colors is not None:
            lit = shade.detach() if detach_shading else shade
            colored = self.compose(hits, lit[:, None] * self.colors(hits, vertex_colors))
        geometry = None
        if gray:
            geometry = self.compose(hits, (shade * self.render.gray)[:, None].expand(-1, 3))
        return colored, geometry
