"""Probabilities on vertices that an edit created.

Two ways, chosen per call and always reported:

* ``"field"``: query the saved :class:`~hl.field.HighlightField` at the new
  positions (it maps original-frame coordinates through its own
  normaliser, so any meshing of the same object can be queried);
* ``"interpolate"``: barycentric interpolation of the old ``p`` at the
  closest point of the old surface (libigl AABB closest point).

``"auto"`` picks the field when the mesh has one.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from hl.errors import InputError

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh

log = logging.getLogger("edits")

#: Accepted values of ``p_from``.
P_SOURCES = ("auto", "field", "interpolate")

#: How each source is worded in messages.
DESCRIBE = {"field": "queried from the saved field",
            "interpolate": "interpolated at the closest surface point (barycentric)",
            "matrix": "carried by the subdivision matrix"}


def closest_point_probabilities(V: np.ndarray, F: np.ndarray, p: np.ndarray,
                                points: np.ndarray) -> np.ndarray:
    """Interpolate per-vertex ``p`` at the closest surface point to each query.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    p : (n,) float32
    points : (k, 3) float64

    Returns
    -------
    (k,) float32
        ``sum_j b_j p[F[f, j]]`` where ``f`` is the closest face and ``b``
        the barycentric coordinates of the closest point on it. A constant
        ``p`` is reproduced exactly.
    """
    if len(points) == 0:
        return np.zeros(0, np.float32)
    _, fid, bary = closest_points(V, F, points)
    values = np.einsum("kj,kj->k", bary, np.asarray(p, np.float64)[np.asarray(F)[fid]])
    return np.clip(values, 0.0, 1.0).astype(np.float32)


def closest_points(V: np.ndarray, F: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The closest surface point to each query, as a face and barycentric coordinates (libigl AABB).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    points : (k, 3) float64

    Returns
    -------
    squared_distance : (k,) float64
    fid : (k,) int64
        The face the closest point lies on.
    bary : (k, 3) float64
        Its barycentric coordinates there (non-negative, summing to 1).
    """
    import igl

    points = np.ascontiguousarray(points, dtype=np.float64)
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    squared, fid, closest = igl.point_mesh_squared_distance(points, V, F)
    fid = np.asarray(fid, dtype=np.int64).ravel()
    tri = F[fid]
    bary = igl.barycentric_coordinates(closest, V[tri[:, 0]], V[tri[:, 1]], V[tri[:, 2]])
    bary = np.clip(np.nan_to_num(bary, nan=-1.0), 0.0, None)
    total = bary.sum(axis=1)
    # Degenerate closest triangle: fall back to its nearest corner.
    bad = ~(total > 0)
    if np.any(bad):
        d = np.linalg.norm(V[tri[bad]] - closest[bad, None, :], axis=2)
        bary[bad] = 0.0
        bary[np.flatnonzero(bad), np.argmin(d, axis=1)] = 1.0
        total[bad] = 1.0
    bary /= total[:, None]
    return np.asarray(squared, dtype=np.float64).ravel(), fid, bary


def resolve_source(hm: "HighlightedMesh", p_from: str) -> str:
    """``"field"`` or ``"interpolate"`` for ``p_from`` in :data:`P_SOURCES`."""
    if p_from not in P_SOURCES:
        raise InputError(f"unknown p source '{p_from}' (choose from {', '.join(P_SOURCES)})")
    if p_from == "field" and hm.field is None:
        raise InputError("p_from='field' but this mesh carries no field "
                         "(probabilities from a file, or an edit that moved vertices dropped it)")
    if p_from == "auto":
        return "field" if hm.field is not None else "interpolate"
    return p_from


def probabilities_at(hm: "HighlightedMesh", points: np.ndarray, p_from: str = "auto") -> tuple[np.ndarray, str]:
    """p at arbitrary points on (or near) ``hm``'s surface.

    Parameters
    ----------
    hm : HighlightedMesh
    points : (k, 3) float64
        Original-frame coordinates.
    p_from : {"auto", "field", "interpolate"}

    Returns
    -------
    p : (k,) float32
    how : {"field", "interpolate"}
        The way that was used.
    """
    how = resolve_source(hm, p_from)
    points = np.asarray(points, dtype=np.float64)
    if how == "field":
        p = np.clip(hm.field.query(points), 0.0, 1.0).astype(np.float32)
    else:
        p = closest_point_probabilities(hm.V, hm.F, hm.p, points)
    return p, how


def report(op: str, n_new: int, how: str, extra: str = "") -> str:
    """Log (and return) the one line that says where p on new vertices came from."""
    message = f"{op}: p on {n_new} new vertices {DESCRIBE[how]}{extra}"
    log.info(message)
    return message
