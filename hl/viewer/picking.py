"""Click -> vertex: the click's ray cast against the mesh itself.

The browser reports a click as a ray (camera position and direction through the clicked pixel,
world coordinates). The ray is intersected with the triangles (Embree through trimesh when
``embreex`` is installed, trimesh's own intersector otherwise), and the vertex of the hit triangle
nearest to the hit point is the one clicked: what is under the cursor, even on thin parts
or behind silhouettes, with no guess made in screen space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pick:
    """Where a ray met the mesh.

    Attributes
    ----------
    vertex : int
        The hit triangle's vertex nearest to the hit point (input vertex order).
    face : int
    point : (3,) float64
        Hit point, in the frame of the vertices given to :class:`Picker`.
    distance : float
        Along the ray, in units of the (normalised) direction.
    """

    vertex: int
    face: int
    point: np.ndarray
    distance: float


class Picker:
    """Ray casts against one triangle mesh (the acceleration structure is built once).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    """

    def __init__(self, V: np.ndarray, F: np.ndarray):
        import trimesh

        self.V = np.asarray(V, np.float64)
        self.F = np.asarray(F, np.int64)
        self._mesh = trimesh.Trimesh(self.V, self.F, process=False)

    def pick(self, origin, direction) -> Pick | None:
        """The first hit of the ray ``origin + t * direction`` (t > 0), or None if it misses.

        Parameters
        ----------
        origin, direction : (3,) array_like of float
        """
        origin = np.asarray(origin, np.float64).reshape(1, 3)
        direction = np.asarray(direction, np.float64).reshape(1, 3)
        norm = np.linalg.norm(direction)
        if not np.isfinite(norm) or norm == 0:
            return None
        direction = direction / norm
        points, _, faces = self._mesh.ray.intersects_location(origin, direction, multiple_hits=False)
        if len(faces) == 0:
            return None
        # trimesh's Embree path may report several hits per ray; keep the nearest
        t = (points - origin) @ direction[0]
        best = int(np.argmin(np.where(t > 0, t, np.inf)))
        face, point = int(faces[best]), points[best]
        corners = self.F[face]
        vertex = int(corners[np.argmin(np.linalg.norm(self.V[corners] - point, axis=1))])
        return Pick(vertex, face, point.copy(), float(t[best]))
