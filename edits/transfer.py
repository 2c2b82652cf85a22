"""Transfer: put the region on another meshing of the same object.

The other mesh must lie in the same coordinates (same object, same pose);
its p comes from the field when there is one (queried in the field's own
frame through its normaliser) and otherwise from closest-point
interpolation on the source surface.
"""

from __future__ import annotations

import logging
import os
from typing import TYPE_CHECKING

import numpy as np

from .carry import P_SOURCES, probabilities_at, report
from .plugin import EditPlugin
from .region import bbox_diagonal

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh

log = logging.getLogger("edits")

#: Bounding boxes further apart than this fraction of the diagonal draw a warning.
MISALIGNED = 0.05


def transfer(hm: "HighlightedMesh", V: np.ndarray, F: np.ndarray, *, p_from: str = "auto") -> "HighlightedMesh":
    """The region of ``hm`` on the mesh ``(V, F)``.

    Parameters
    ----------
    hm : HighlightedMesh
        Source surface and region.
    V : (n', 3) float64
    F : (m', 3) int64
        The target meshing, in the same coordinates.
    p_from : {"auto", "field", "interpolate"}

    Returns
    -------
    HighlightedMesh
        ``(V, F)`` in their own order with the transferred p; field kept.
    """
    from hl.mesh import validate_mesh

    target = validate_mesh(V, F)
    gap = max(np.abs(target.V.min(0) - hm.V.min(0)).max(), np.abs(target.V.max(0) - hm.V.max(0)).max())
    diag = bbox_diagonal(hm.V)
    if gap > MISALIGNED * diag:
        log.warning("transfer: the meshes' bounding boxes differ by %.1f%% of the diagonal; "
                    "are they in the same coordinates?", 100 * gap / diag)
    p, how = probabilities_at(hm, target.V, p_from)
    report("transfer", len(target.V), how)
    return hm.replace(V=target.V, F=target.F, p=p)


def transfer_to_file(hm: "HighlightedMesh", path: str | os.PathLike, *, p_from: str = "auto") -> "HighlightedMesh":
    """:func:`transfer` onto the mesh in file ``path`` (any format hl reads)."""
    from hl.mesh import load_mesh

    other = load_mesh(path)
    return transfer(hm, other.V, other.F, p_from=p_from)


def _add_arguments(parser) -> None:
    parser.add_argument("--to", required=True, metavar="OTHER_MESH",
                        help="the other meshing of the same object (same coordinates)")
    parser.add_argument("--p-from", choices=P_SOURCES, default="auto",
                        help="the saved field, or closest-point interpolation (auto: the field when there is one)")


def _apply(hm, args):
    return transfer_to_file(hm, args.to, p_from=args.p_from)


PLUGIN = EditPlugin(
    name="transfer",
    summary="put the region on another meshing of the same object (--to OTHER_MESH)",
    add_arguments=_add_arguments,
    apply=_apply,
    description="Replace the mesh with --to OTHER_MESH (same object, same coordinates) and give its "
                "vertices p: from the saved field when there is one, otherwise by barycentric "
                "interpolation at the closest point of the current surface.",
)
