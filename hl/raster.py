"""Rasterisation into G-buffers: which face each pixel sees, where, how lit.

Geometry never changes during an optimisation, only colours do, so each view
is rasterised once into a :class:`GBuffer` and shading is a gather.

Two backends give the same answer: ``embree`` casts one ray per pixel
centre with Intel Embree (through ``embreex``), fast on large meshes;
``torch`` is a vectorised z-buffer written here (screen-space bounding boxes
give candidate pixel/face pairs, an exact ray/triangle test the hit and its
barycentrics), the fallback when embreex is absent and the tests' reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .camera import Camera


@dataclass
class GBuffer:
    """What one view sees, for the covered pixels only.

    Attributes
    ----------
    resolution : int
    pixels : (k,) int64
        Row-major indices of covered pixels.
    fid : (k,) int64
        Face seen at each covered pixel.
    bary : (k, 3) float32
        Barycentric coordinates of the hit in that face.
    points : (k, 3) float32
        Hit positions (normalised frame).
    shade : (k,) float32
        Lighting factor at the hit (head light).
    """

    resolution: int
    pixels: np.ndarray
    fid: np.ndarray
    bary: np.ndarray
    points: np.ndarray
    shade: np.ndarray

    def face_image(self) -> np.ndarray:
        """(resolution, resolution) int64 face ids, -1 on the background."""
        image = np.full(self.resolution**2, -1, dtype=np.int64)
        image[self.pixels] = self.fid
        return image.reshape(self.resolution, self.resolution)


def available_backends() -> list[str]:
    """Backends usable here, fastest first."""
    try:
        import embreex  # noqa: F401

        return ["embree", "torch"]
    except ImportError:
        return ["torch"]


class Rasterizer:
    """Rasterises one mesh from many cameras; build once, call per view.

    Parameters
    ----------
    V : (n, 3) float64
        Vertices in the normalised frame.
    F : (m, 3) int64
    backend : {'auto', 'embree', 'torch'}
    ambient, diffuse : float
        Shade = ambient + diffuse * |cos(face normal, ray)|.
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, backend: str = "auto",
                 ambient: float = 0.4, diffuse: float = 0.6):
        self.V, self.F = np.asarray(V, np.float64), np.asarray(F, np.int64)
        if backend == "auto":
            backend = available_backends()[0]
        if backend not in available_backends():
            raise RuntimeError(f"rasteriser backend '{backend}' is not available (is embreex installed?)")
        self.backend = backend
        self.ambient, self.diffuse = ambient, diffuse
        normals = np.cross(self.V[self.F[:, 1]] - self.V[self.F[:, 0]], self.V[self.F[:, 2]] - self.V[self.F[:, 0]])
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        self.face_normals = normals / np.where(length > 0, length, 1)
        self._scene = None
        if backend == "embree":
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            self._scene = rtcore_scene.EmbreeScene()
            # embreex keeps a reference to the arrays it is given
            self._embree_mesh = TriangleMesh(self._scene, self.V.astype(np.float32), self.F.astype(np.int32))

    def __call__(self, camera: Camera, resolution: int) -> GBuffer:
        directions = camera.ray_directions(resolution)
        if self.backend == "embree":
            pixels, fid, t = self._cast_embree(camera, directions)
        else:
            pixels, fid, t = _zbuffer_torch(self.V, self.F, camera, directions, resolution)
        points = camera.position[None] + t[:, None] * directions[pixels]
        bary = _barycentric(points, self.V[self.F[fid]])
        cos = np.abs(np.einsum("ij,ij->i", self.face_normals[fid], directions[pixels]))
        shade = self.ambient + self.diffuse * cos
        return GBuffer(resolution, pixels, fid, bary.astype(np.float32), points.astype(np.float32),
                       shade.astype(np.float32))

    def _cast_embree(self, camera: Camera, directions: np.ndarray):
        origins = np.broadcast_to(camera.position.astype(np.float32), directions.shape).copy()
        hit = self._scene.run(origins, directions.astype(np.float32), output=1)
        fid = hit["primID"].astype(np.int64)
        pixels = np.flatnonzero(fid >= 0)
        return pixels, fid[pixels], hit["tfar"][pixels].astype(np.float64)


def _barycentric(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (k, 3) of points (k, 3) in triangles (k, 3, 3), clipped to the triangle."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, points - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    denom = d00 * d11 - d01 * d01
    denom = np.where(np.abs(denom) > 0, denom, 1)
    v = (d11 * d20 - d01 * d21) / denom
    w = (d00 * d21 - d01 * d20) / denom
    bary = np.clip(np.stack([1 - v - w, v, w], axis=1), 0, 1)
    return bary / np.maximum(bary.sum(axis=1, keepdims=True), 1e-12)


def _zbuffer_torch(V, F, camera: Camera, directions: np.ndarray, resolution: int, chunk: int = 2_000_000):
    """Nearest hit per pixel by exact ray/triangle tests on bounding-box candidates.

    Returns covered pixel indices (k,), their face ids (k,) and ray distances (k,).
    """
    Vt = torch.from_numpy(V)
    Ft = torch.from_numpy(F)
    D = torch.from_numpy(directions)
    origin = torch.from_numpy(camera.position)
    uv, depth = camera.project(V, resolution)
    uv, depth = torch.from_numpy(uv), torch.from_numpy(depth)
    tri_uv, tri_depth = uv[Ft], depth[Ft]
    visible = (tri_depth > 1e-6).all(dim=1)  # the mesh lies inside the unit sphere, the camera outside
    lo = torch.floor(tri_uv.amin(dim=1) - 0.5).clamp(0, resolution - 1).long()
    hi = torch.ceil(tri_uv.amax(dim=1) - 0.5).clamp(0, resolution - 1).long()
    faces = torch.nonzero(visible & (hi >= lo).all(dim=1)).squeeze(1)
    width = (hi[faces, 0] - lo[faces, 0] + 1)
    height = (hi[faces, 1] - lo[faces, 1] + 1)
    counts = width * height
    best_t = torch.full((resolution * resolution,), float("inf"), dtype=torch.float64)
    best_f = torch.full((resolution * resolution,), -1, dtype=torch.int64)
    # process faces in groups whose candidate pairs fit in `chunk`; best_t only
    # decreases, so the last face written for a pixel is its nearest hit
    cumulative = torch.cumsum(counts, 0)
    cuts = torch.searchsorted(cumulative, torch.arange(chunk, max(chunk, int(cumulative[-1]) if len(faces) else 0), chunk))
    edges = [0, *torch.unique(cuts).tolist(), len(faces)]
    for start, stop in zip(edges[:-1], edges[1:]):
        if stop <= start:
            continue
        f = faces[start:stop]
        c = counts[start:stop]
        pair_face = torch.repeat_interleave(f, c)
        offset = torch.arange(int(c.sum())) - torch.repeat_interleave(torch.cumsum(c, 0) - c, c)
        w = torch.repeat_interleave(width[start:stop], c)
        col = lo[pair_face, 0] + offset % w
        row = lo[pair_face, 1] + offset // w
        pix = row * resolution + col
        t = _ray_triangle(origin, D[pix], Vt[Ft[pair_face]])
        hit = torch.isfinite(t)
        pix, t, pair_face = pix[hit], t[hit], pair_face[hit]
        best_t.scatter_reduce_(0, pix, t, reduce="amin")
        winner = t <= best_t[pix]
        best_f[pix[winner]] = pair_face[winner]
    covered = torch.nonzero(best_f >= 0).squeeze(1)
    return covered.numpy(), best_f[covered].numpy(), best_t[covered].numpy()


def _ray_triangle(origin: torch.Tensor, d: torch.Tensor, tri: torch.Tensor) -> torch.Tensor:
    """Distance along rays ``d`` (k, 3) from ``origin`` to triangles (k, 3, 3); inf on a miss (Möller–Trumbore)."""
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    pvec = torch.cross(d, e2, dim=1)
    det = (e1 * pvec).sum(1)
    ok = det.abs() > 1e-14
    inv = 1.0 / torch.where(ok, det, torch.ones_like(det))
    tvec = origin[None] - tri[:, 0]
    u = (tvec * pvec).sum(1) * inv
    qvec = torch.cross(tvec, e1, dim=1)
    v = (d * qvec).sum(1) * inv
    t = (e2 * qvec).sum(1) * inv
    eps = 1e-9
    hit = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & (t > 0)
    return torch.where(hit, t, torch.full_like(t, float("inf")))
