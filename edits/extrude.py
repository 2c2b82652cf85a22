"""Extrude: push the region out (or in) along the surface normals.

Every region vertex moves along its area-weighted vertex normal, computed
on the surface before the edit. Hard mode moves vertices with
``p >= threshold`` by exactly ``distance``; soft mode moves every vertex by
``p * distance``.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from .plugin import EditPlugin
from .region import check_threshold, to_mesh_units
from .displace import displaced

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh

log = logging.getLogger("edits")


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals (libigl).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    (n, 3) float64
        Zero rows for vertices that no face uses (or whose faces cancel out).
    """
    import igl

    N = igl.per_vertex_normals(np.ascontiguousarray(V, np.float64), np.ascontiguousarray(F, np.int64),
                               igl.PerVertexNormalsWeightingType.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA)
    N = np.nan_to_num(np.asarray(N, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    length = np.linalg.norm(N, axis=1)
    N[~(np.abs(length - 1) < 1e-6)] = 0.0  # only trust properly normalised normals
    return N


def extrude(hm: "HighlightedMesh", distance: float = 0.02, *, absolute: bool = False,
            soft: bool = False, threshold: float = 0.5) -> "HighlightedMesh":
    """Move region vertices along their vertex normals.

    Parameters
    ----------
    hm : HighlightedMesh
    distance : float
        Fraction of the bounding-box diagonal (mesh units if ``absolute``);
        negative pushes inwards.
    absolute : bool
    soft : bool
        Scale each vertex's move by its p instead of thresholding.
    threshold : float
        Hard mode moves vertices with ``p >= threshold``.

    Returns
    -------
    HighlightedMesh
        Same faces, vertex order and p. The field is dropped when any
        vertex moved: it describes the unedited surface.

    Examples
    --------
    >>> out = extrude(hm, 0.02)                 # doctest: +SKIP
    >>> out = extrude(hm, 0.05, soft=True)      # doctest: +SKIP
    """
    threshold = check_threshold(threshold)
    d = to_mesh_units(distance, hm.V, absolute, "distance")
    weight = hm.p.astype(np.float64) if soft else (hm.p >= threshold).astype(np.float64)
    N = vertex_normals(hm.V, hm.F)
    no_normal = (weight > 0) & ~N.any(axis=1)
    if np.any(no_normal):
        log.warning("extrude: %d region vertices have no normal (unused or degenerate) and stay put",
                    int(no_normal.sum()))
    return displaced(hm, (weight * d)[:, None] * N, "extrude")


def _add_arguments(parser) -> None:
    parser.add_argument("--distance", type=float, default=0.02, metavar="D",
                        help="how far to move, as a fraction of the bounding-box diagonal "
                             "(negative: inwards; default %(default)s)")
    parser.add_argument("--absolute", action="store_true", help="--distance is in mesh units")
    parser.add_argument("--soft", action="store_true", help="move each vertex by p * D instead of thresholding")
    parser.add_argument("--threshold", type=float, default=0.5, metavar="T",
                        help="hard mode: move vertices with p >= this (default %(default)s)")


def _apply(hm, args):
    return extrude(hm, args.distance, absolute=args.absolute, soft=args.soft, threshold=args.threshold)


PLUGIN = EditPlugin(
    name="extrude",
    summary="move region vertices along their area-weighted normals",
    add_arguments=_add_arguments,
    apply=_apply,
    description="Move region vertices along their area-weighted vertex normals (computed on the input "
                "surface). Hard mode moves vertices with p >= --threshold by D; --soft moves every "
                "vertex by p*D. Faces, vertex order and p are unchanged.",
)
