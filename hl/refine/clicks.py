"""Clicks: vertex ids marked "in" or "out", checked, snapped from points, merged with earlier ones.

A click is a vertex id in the input mesh's vertex order. Points in mesh
coordinates (what a viewer's ray cast gives) are snapped to their nearest
vertex. This is the one validation layer for clicks: everything here
raises :class:`~hl.errors.InputError` for a user's mistake.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

#: A point is "on the mesh" when its nearest vertex is at most this share of the
#: bounding-box diagonal away; farther points are almost surely in another frame.
MAX_SNAP_DISTANCE = 0.1


def check_vertex_ids(ids, n_vertices: int, what: str = "vertex ids") -> np.ndarray:
    """Validate clicked vertex ids.

    Parameters
    ----------
    ids : sequence of int
    n_vertices : int
        Vertices of the mesh; ids must lie in ``[0, n_vertices)``.
    what : str
        Names the list in error messages (e.g. ``"include"``).

    Returns
    -------
    (k,) int64, sorted, without repeats.
    """
    try:
        values = np.atleast_1d(np.asarray(ids))
    except (TypeError, ValueError):
        raise InputError(f"{what}: expected a flat list of vertex ids") from None
    if values.size == 0:
        return np.zeros(0, np.int64)
    if values.ndim != 1:
        raise InputError(f"{what}: expected a flat list of vertex ids, got shape {values.shape}")
    if values.dtype.kind == "f" and np.all(np.isfinite(values)) and np.all(values == np.round(values)):
        values = values.astype(np.int64)
    if values.dtype.kind not in "iu" or values.dtype == bool:
        raise InputError(f"{what}: vertex ids must be integers")
    bad = values[(values < 0) | (values >= n_vertices)]
    if bad.size:
        raise InputError(f"{what}: vertex id {int(bad[0])} is out of range (the mesh has {n_vertices} "
                         f"vertices, ids 0..{n_vertices - 1})")
    return np.unique(values.astype(np.int64))


def snap_to_vertices(points, V: np.ndarray, what: str = "points") -> np.ndarray:
    """Nearest vertex of each point.

    Parameters
    ----------
    points : (k, 3) array_like of float
        In the mesh's own coordinates.
    V : (n, 3) float64

    Returns
    -------
    (k,) int64 vertex ids (in point order, repeats kept).
    """
    from scipy.spatial import cKDTree

    try:
        P = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what}: expected (k, 3) numbers") from None
    if P.size == 0:
        return np.zeros(0, np.int64)
    P = P.reshape(1, -1) if P.ndim == 1 and P.size == 3 else P
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"{what}: expected (k, 3) coordinates, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise InputError(f"{what}: coordinates must be finite numbers")
    distance, ids = cKDTree(V).query(P)
    limit = MAX_SNAP_DISTANCE * float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    far = np.flatnonzero(distance > limit)
    if far.size:
        x, y, z = P[far[0]]
        raise InputError(f"{what}: point {x:g},{y:g},{z:g} is {distance[far[0]]:.3g} from the nearest vertex, "
                         f"off the mesh (give points in the mesh file's coordinates)")
    return ids.astype(np.int64)


def merge_clicks(include: np.ndarray, exclude: np.ndarray, earlier: dict | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """New clicks plus earlier ones (a new click on a vertex replaces an earlier opposite one).

    Parameters
    ----------
    include, exclude : (k,) int64
        This refinement's clicks; a vertex in both is an error.
    earlier : dict, optional
        ``{"include": [...], "exclude": [...]}`` recorded by a previous refinement
        (already validated against the same mesh).

    Returns
    -------
    include, exclude : (k,) int64, sorted, disjoint.
    """
    both = np.intersect1d(include, exclude)
    if both.size:
        raise InputError(f"vertex {int(both[0])} is marked both in (include) and out (exclude)")
    if earlier:
        old_in = np.asarray(earlier.get("include", []), np.int64)
        old_out = np.asarray(earlier.get("exclude", []), np.int64)
        include = np.union1d(include, np.setdiff1d(old_in, exclude))
        exclude = np.union1d(exclude, np.setdiff1d(old_out, include))
    return include.astype(np.int64), exclude.astype(np.int64)
