"""Subdivide: split every triangle into four, ``levels`` times.

``midpoint`` keeps every vertex where it is and adds edge midpoints;
``loop`` is Loop subdivision (vertices move to the smooth limit surface).
Old vertices keep their index and their p; new vertices come after them.
Their p is queried from the field when the mesh has one, otherwise carried
by the subdivision matrix (for midpoint that is exactly linear
interpolation along the edge).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from hl.errors import InputError

from .carry import report, resolve_source
from .plugin import EditPlugin

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh

METHODS = ("loop", "midpoint")
#: Each level multiplies the face count by four; refuse what cannot fit in memory.
MAX_FACES = 50_000_000


def subdivision_matrix(F: np.ndarray, n_vertices: int, method: str = "midpoint"):
    """One level of subdivision as a sparse matrix (libigl).

    Parameters
    ----------
    F : (m, 3) int64
    n_vertices : int
    method : {"midpoint", "loop"}

    Returns
    -------
    S : (n_new, n_vertices) scipy.sparse.csr_matrix
        ``V_new = S @ V``; the first ``n_vertices`` rows are the old vertices.
    F_new : (4m, 3) int64
    """
    import igl
    from scipy.sparse import csr_matrix

    if method not in METHODS:
        raise InputError(f"unknown subdivision method '{method}' (choose from {', '.join(METHODS)})")
    fn = igl.loop_matrix if method == "loop" else igl.upsample_matrix
    F = np.ascontiguousarray(F, dtype=np.int64)
    used = np.unique(F)
    if len(used) == n_vertices:
        S, F_new = fn(F, int(n_vertices))
        return S.tocsr(), np.asarray(F_new, dtype=np.int64)
    # libigl's loop_matrix crashes on vertices that no face uses: subdivide the used ones,
    # then put the unused ones back in place (they stay where they are).
    compact = np.full(n_vertices, -1, dtype=np.int64)
    compact[used] = np.arange(len(used))
    S_used, F_used = fn(np.ascontiguousarray(compact[F]), len(used))
    S_used = S_used.tocsr().tocoo()
    n_new = S_used.shape[0] - len(used)
    rows = np.where(S_used.row < len(used), used[np.minimum(S_used.row, len(used) - 1)],
                    S_used.row - len(used) + n_vertices)
    S = csr_matrix((S_used.data, (rows, used[S_used.col])), shape=(n_vertices + n_new, n_vertices))
    unused = np.setdiff1d(np.arange(n_vertices), used)
    S = S + csr_matrix((np.ones(len(unused)), (unused, unused)), shape=S.shape)
    F_used = np.asarray(F_used, dtype=np.int64)
    back = np.concatenate([used, np.arange(n_vertices, n_vertices + n_new)])
    return S.tocsr(), back[F_used]


def subdivide(hm: "HighlightedMesh", levels: int = 1, method: str = "loop", *,
              p_from: str = "auto") -> "HighlightedMesh":
    """Subdivide ``levels`` times.

    Parameters
    ----------
    hm : HighlightedMesh
    levels : int >= 1
    method : {"loop", "midpoint"}
    p_from : {"auto", "field", "matrix"}
        Where p on new vertices comes from: the field (``auto`` when there is
        one) or the subdivision matrix (``auto`` otherwise).

    Returns
    -------
    HighlightedMesh
        The first ``len(hm.V)`` vertices are the input's, with their p; the
        field is kept.
    """
    levels = int(levels)
    if levels < 1:
        raise InputError(f"levels must be at least 1, got {levels}")
    if len(hm.F) * 4 ** levels > MAX_FACES:
        raise InputError(f"{levels} levels would make {len(hm.F) * 4 ** levels:,} faces "
                         f"(limit {MAX_FACES:,}); use fewer levels")
    if p_from not in ("auto", "field", "matrix"):
        raise InputError(f"unknown p source '{p_from}' (choose from auto, field, matrix)")
    how = "matrix" if p_from == "matrix" else ("field" if p_from == "field" else
                                               ("field" if hm.field is not None else "matrix"))
    if how == "field":
        resolve_source(hm, "field")
    V, F, p = hm.V, hm.F, hm.p.astype(np.float64)
    n0 = len(V)
    for _ in range(levels):
        S, F = subdivision_matrix(F, len(V), method)
        n = len(V)
        V_new = np.asarray(S @ V)
        if how == "field":
            p_added = hm.field.query(V_new[n:]).astype(np.float64)
        else:
            p_added = np.asarray(S[n:] @ p)
        p = np.concatenate([p, np.clip(p_added, 0.0, 1.0)])
        V = V_new
    report("subdivide", len(V) - n0, how, f" ({method}, {levels} level{'s' if levels > 1 else ''})")
    return hm.replace(V=V, F=F, p=p.astype(np.float32))


def _add_arguments(parser) -> None:
    parser.add_argument("--levels", type=int, default=1, help="times to split each triangle in four "
                                                              "(default %(default)s)")
    parser.add_argument("--method", choices=METHODS, default="loop",
                        help="loop (smooth) or midpoint (vertices stay on the surface; default %(default)s)")
    parser.add_argument("--p-from", choices=("auto", "field", "matrix"), default="auto",
                        help="p on new vertices: the saved field, or the subdivision matrix "
                             "(auto: the field when there is one)")


def _apply(hm, args):
    return subdivide(hm, args.levels, args.method, p_from=args.p_from)


PLUGIN = EditPlugin(
    name="subdivide",
    summary="split every triangle into four (loop or midpoint), --levels times",
    add_arguments=_add_arguments,
    apply=_apply,
    description="Split every triangle into four, --levels times, by Loop or midpoint subdivision "
                "(libigl). Input vertices keep their index and p; p on new vertices comes from the "
                "saved field when there is one, otherwise from the subdivision matrix.",
)
