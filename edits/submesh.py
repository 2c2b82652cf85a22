"""Keeping a subset of faces, with the vertices they use and their p."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from hl.errors import InputError

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh


def keep_faces(hm: "HighlightedMesh", keep: np.ndarray,
               empty_message: str = "no faces would remain") -> tuple["HighlightedMesh", np.ndarray]:
    """The faces ``keep`` of ``hm``, with unreferenced vertices dropped.

    Surviving vertices keep their relative order and their p; the field is
    kept (the surface that remains is unchanged).

    Parameters
    ----------
    hm : HighlightedMesh
    keep : (m,) bool
        Faces to keep.
    empty_message : str
        The :class:`InputError` message when no face is kept.

    Returns
    -------
    HighlightedMesh
    vertex_index : (n_out,) int64
        ``vertex_index[i]`` is the input index of output vertex ``i``.
    """
    keep = np.asarray(keep, dtype=bool)
    if not np.any(keep):
        raise InputError(empty_message)
    F = hm.F[keep]
    used = np.zeros(len(hm.V), dtype=bool)
    used[F.ravel()] = True
    vertex_index = np.flatnonzero(used).astype(np.int64)
    remap = np.full(len(hm.V), -1, dtype=np.int64)
    remap[vertex_index] = np.arange(len(vertex_index))
    out = hm.replace(V=hm.V[vertex_index], F=remap[F], p=hm.p[vertex_index])
    return out, vertex_index
