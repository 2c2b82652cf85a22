"""A correction of the field that lives on the surface: log-odds offsets at vertices, queryable anywhere.

The paper's network has no positional encoding, so it cannot draw a
boundary finer than its own resolution: two neighbouring vertices either
side of a true edge get nearly the same value. A click near a boundary asks
for exactly that. :class:`SurfaceCorrection` adds to the network's log-odds
an offset given at the vertices a refinement corrected, linear over the
triangles around them (barycentric) and zero at every other vertex.

It is queried at any point, so that a refined field still transfers to
another meshing of the same surface (remeshed, subdivided, decimated): the
offset of the closest point on the corrected triangles (libigl's AABB
tree), faded to 0 between half a mean edge and a whole one away from them,
so that another surface close in space is left alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The offset fades from full to 0 between half this and this many mean edge lengths of the corrected
#: triangles away from them (a remeshed copy's vertices lie well within it).
REACH_EDGES = 1.0
#: Keys of the correction's tensors in ``field.safetensors``.
PREFIX = "correction."


@dataclass
class SurfaceCorrection:
    """Log-odds offsets on a patch of the surface, in the field's unit frame.

    Attributes
    ----------
    V : (m, 3) float64
        The corrected vertices and the other corners of their triangles, unit frame.
    F : (k, 3) int64
        Every triangle with a corrected vertex, indices into ``V``.
    offsets : (m,) float32
        Log-odds added at each of ``V`` (0 at corners that were not corrected).
    tolerance : float
        Distance (unit frame) from the triangles at which the offset has faded to 0.
    """

    V: np.ndarray
    F: np.ndarray
    offsets: np.ndarray
    tolerance: float

    @classmethod
    def from_vertex_offsets(cls, V_unit: np.ndarray, F: np.ndarray, offsets: np.ndarray) -> "SurfaceCorrection | None":
        """The correction that adds ``offsets`` (n,) at the vertices ``V_unit`` (n, 3) of the mesh ``F`` (f, 3).

        Returns None where every offset is 0.
        """
        offsets = np.asarray(offsets, np.float32)
        corrected = offsets != 0
        if not corrected.any():
            return None
        faces = np.asarray(F, np.int64)
        faces = faces[corrected[faces].any(axis=1)]
        used, local = np.unique(faces, return_inverse=True)
        V = np.asarray(V_unit, np.float64)[used]
        F_local = local.reshape(-1, 3).astype(np.int64)
        edges = np.linalg.norm(V[F_local] - V[np.roll(F_local, 1, axis=1)], axis=2)
        return cls(V, F_local, offsets[used], float(REACH_EDGES * edges.mean()))

    def query(self, unit_points: np.ndarray) -> np.ndarray:
        """The offset (N,) float32 at ``unit_points`` (N, 3), positions in the field's unit frame."""
        import igl

        P = np.ascontiguousarray(unit_points, np.float64)
        out = np.zeros(len(P), np.float32)
        # only points in the corrected patch's box (grown by the tolerance) can get anything: on a big mesh
        # with a small patch that skips most of the closest-point queries
        near = np.all((P >= self.V.min(axis=0) - self.tolerance) & (P <= self.V.max(axis=0) + self.tolerance), axis=1)
        if not near.any():
            return out
        P = P[near]
        squared, face, closest = igl.point_mesh_squared_distance(P, self.V, self.F)
        corners = self.F[face]
        with np.errstate(invalid="ignore", divide="ignore"):  # a degenerate triangle: its nearest corner below
            bary = igl.barycentric_coordinates(closest, self.V[corners[:, 0]], self.V[corners[:, 1]],
                                               self.V[corners[:, 2]])
        bad = ~np.isfinite(bary).all(axis=1)
        if bad.any():
            gaps = np.linalg.norm(self.V[corners[bad]] - closest[bad, None], axis=2)
            bary[bad] = np.eye(3)[gaps.argmin(axis=1)]
        value = (np.clip(bary, 0.0, 1.0) * self.offsets[corners]).sum(axis=1)
        fade = np.clip(2.0 - 2.0 * np.sqrt(squared) / self.tolerance, 0.0, 1.0)
        out[near] = value * fade
        return out

    def tensors(self) -> dict:
        """The arrays to store beside the network's weights (torch tensors, keys under :data:`PREFIX`)."""
        import torch

        return {PREFIX + "V": torch.from_numpy(np.ascontiguousarray(self.V, np.float64)),
                PREFIX + "F": torch.from_numpy(np.ascontiguousarray(self.F, np.int64)),
                PREFIX + "offsets": torch.from_numpy(np.ascontiguousarray(self.offsets, np.float32))}

    @classmethod
    def from_tensors(cls, tensors: dict, tolerance: float) -> "SurfaceCorrection":
        """Read :meth:`tensors` back; raises ValueError when they do not fit together."""
        V = tensors[PREFIX + "V"].numpy().astype(np.float64)
        F = tensors[PREFIX + "F"].numpy().astype(np.int64)
        offsets = tensors[PREFIX + "offsets"].numpy().astype(np.float32)
        if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or offsets.shape != (len(V),):
            raise ValueError("correction arrays of the wrong shapes")
        if len(F) == 0 or F.min() < 0 or F.max() >= len(V) or not np.isfinite(V).all() \
                or not np.isfinite(offsets).all() or not (np.isfinite(tolerance) and tolerance > 0):
            raise ValueError("correction arrays out of range")
        return cls(V, F, offsets, float(tolerance))
