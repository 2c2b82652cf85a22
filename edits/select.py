"""Select: keep only the region."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from .plugin import EditPlugin
from .region import region_mask
from .submesh import keep_faces

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh

log = logging.getLogger("edits")


def select(hm: "HighlightedMesh", *, threshold: float = 0.5) -> "HighlightedMesh":
    """Keep only faces whose three vertices are all in the region.

    Parameters
    ----------
    hm : HighlightedMesh
    threshold : float
        Region = ``p >= threshold``.

    Returns
    -------
    HighlightedMesh
        Those faces in input order, the vertices they use in input order,
        with their p.
    """
    region = region_mask(hm.p, threshold)
    keep = region[hm.F].all(axis=1)
    out, _ = keep_faces(hm, keep, f"select: no face has all three vertices in the region (p >= {threshold:g}); "
                                 "nothing would remain")
    log.info("select: kept %d of %d faces and %d of %d vertices", int(keep.sum()), len(hm.F),
             len(out.V), len(hm.V))
    return out


def _add_arguments(parser) -> None:
    parser.add_argument("--threshold", type=float, default=0.5, metavar="T",
                        help="region = vertices with p >= this (default %(default)s)")


PLUGIN = EditPlugin(
    name="select",
    summary="keep only the faces whose three vertices are all in the region",
    add_arguments=_add_arguments,
    apply=lambda hm, args: select(hm, threshold=args.threshold),
    description="Keep only faces whose three vertices have p >= --threshold, and the vertices they use.",
)
