"""Stretch: shift the region by a constant vector.

Hard mode shifts vertices with ``p >= threshold`` by the offset; soft mode
shifts every vertex by ``p * offset``, so the region's surroundings stretch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from hl.errors import InputError

from .displace import displaced
from .plugin import EditPlugin
from .region import check_threshold, to_mesh_units

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh


def stretch(hm: "HighlightedMesh", offset, *, absolute: bool = False, soft: bool = False,
            threshold: float = 0.5) -> "HighlightedMesh":
    """Shift region vertices by ``offset``.

    Parameters
    ----------
    hm : HighlightedMesh
    offset : (3,) array_like of float
        Fraction of the bounding-box diagonal per axis (mesh units if ``absolute``).
    absolute, soft, threshold
        As in :func:`edits.extrude.extrude`.

    Returns
    -------
    HighlightedMesh
        Same faces, vertex order and p; the field is dropped when anything moved.

    Examples
    --------
    >>> out = stretch(hm, (0, 0.1, 0))          # doctest: +SKIP
    """
    threshold = check_threshold(threshold)
    offset = np.asarray(offset, dtype=np.float64)
    if offset.shape != (3,):
        raise InputError(f"offset must be three numbers DX DY DZ, got shape {offset.shape}")
    vector = to_mesh_units(offset, hm.V, absolute, "offset")
    weight = hm.p.astype(np.float64) if soft else (hm.p >= threshold).astype(np.float64)
    return displaced(hm, weight[:, None] * vector[None, :], "stretch")


def _add_arguments(parser) -> None:
    parser.add_argument("--offset", type=float, nargs=3, required=True, metavar=("DX", "DY", "DZ"),
                        help="shift, as fractions of the bounding-box diagonal")
    parser.add_argument("--absolute", action="store_true", help="--offset is in mesh units")
    parser.add_argument("--soft", action="store_true", help="shift each vertex by p * offset")
    parser.add_argument("--threshold", type=float, default=0.5, metavar="T",
                        help="hard mode: shift vertices with p >= this (default %(default)s)")


def _apply(hm, args):
    return stretch(hm, args.offset, absolute=args.absolute, soft=args.soft, threshold=args.threshold)


PLUGIN = EditPlugin(
    name="stretch",
    summary="shift region vertices by a constant vector",
    add_arguments=_add_arguments,
    apply=_apply,
    description="Shift region vertices by --offset DX DY DZ (fractions of the bounding-box diagonal, or "
                "mesh units with --absolute). Hard mode shifts vertices with p >= --threshold; --soft "
                "shifts every vertex by p*offset.",
)
