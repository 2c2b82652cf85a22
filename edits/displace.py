"""Moving vertices without changing the topology (extrude, stretch)."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh

log = logging.getLogger("edits")


def displaced(hm: "HighlightedMesh", offsets: np.ndarray, op: str) -> "HighlightedMesh":
    """``hm`` with ``V + offsets``; p and faces unchanged.

    The field is dropped once anything moved: it maps original-frame
    positions to p, so querying it on the moved surface would be wrong.
    Later edits then interpolate p instead.

    Parameters
    ----------
    hm : HighlightedMesh
    offsets : (n, 3) float64
    op : str
        Named in the log line.
    """
    moved = np.any(offsets != 0, axis=1)
    n_moved = int(moved.sum())
    field = hm.field
    if n_moved and field is not None:
        field = None
        log.info("%s: the field describes the unedited surface, so it is not carried on "
                 "(later edits interpolate p)", op)
    log.info("%s: moved %d of %d vertices (largest move %.4g)", op, n_moved, len(hm.V),
             float(np.linalg.norm(offsets, axis=1).max()) if len(offsets) else 0.0)
    return hm.replace(V=hm.V + offsets, field=field)
