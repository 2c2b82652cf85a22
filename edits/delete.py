"""Delete: cut the region out of the mesh."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from .plugin import EditPlugin
from .region import region_mask
from .submesh import keep_faces

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh

log = logging.getLogger("edits")


def delete(hm: "HighlightedMesh", *, threshold: float = 0.5) -> "HighlightedMesh":
    """Remove region vertices and every face that uses one.

    Parameters
    ----------
    hm : HighlightedMesh
    threshold : float
        Region = ``p >= threshold``.

    Returns
    -------
    HighlightedMesh
        Faces that touch no region vertex, in their input order; the
        vertices they use, in input order, with their p. Vertices left
        unreferenced are dropped.
    """
    region = region_mask(hm.p, threshold)
    keep = ~region[hm.F].any(axis=1)
    out, _ = keep_faces(hm, keep, f"delete: every face touches the region (p >= {threshold:g}); nothing would remain")
    log.info("delete: removed %d of %d faces and %d of %d vertices", int((~keep).sum()), len(hm.F),
             len(hm.V) - len(out.V), len(hm.V))
    return out


def _add_arguments(parser) -> None:
    parser.add_argument("--threshold", type=float, default=0.5, metavar="T",
                        help="region = vertices with p >= this (default %(default)s)")


PLUGIN = EditPlugin(
    name="delete",
    summary="remove the region's vertices and every face that uses one",
    add_arguments=_add_arguments,
    apply=lambda hm, args: delete(hm, threshold=args.threshold),
    description="Remove region vertices (p >= --threshold) and every face that uses one; vertices left "
                "without faces are dropped. p rides along with the surviving vertices.",
)
