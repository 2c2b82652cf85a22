"""Style: keep a stylization of the whole shape only inside the region (the paper's "localized editing").

A stylizer such as Text2Mesh colours and displaces the *whole* mesh. With
``w`` the region's weight per vertex, every vertex is blended between the
input (base) and the stylized mesh (see :mod:`edits.layers` for the three
forms a stylized mesh may take)::

    V_out = V + w * (V_styled - V)          c = w * c_styled + (1 - w) * c_base

``w = [p >= threshold]`` (hard, default), ``w = p`` (``soft``), or a hard
boundary softened over a width ``feather`` (a fraction of the bounding-box
diagonal): ``w = smoothstep(1/2 + s / feather)``, where ``s`` is the signed
distance from the vertex to the region's boundary along the mesh's edges
(positive inside; the boundary sits where p crosses the threshold on each
edge, linearly interpolated). So the seam ramps over about ``feather`` instead
of showing the per-vertex staircase. In a texture, ``p`` (or ``s``) is
interpolated to every texel before the weight is taken, so a hard boundary
is crisp inside faces too.

``c_base`` is the input's own colours or texture (``hl-edit`` reads them from
MESH), and gray where it has none.
"""

from __future__ import annotations

import logging
import os
from typing import TYPE_CHECKING

import numpy as np

from hl.errors import InputError

from .layers import MAX_DISTANCE, add_max_distance_option, blend, input_layer, layer_of
from .plugin import EditPlugin
from .region import bbox_diagonal, check_threshold

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh

    from .styled import StyledHighlightedMesh, StyledMesh

log = logging.getLogger("edits")


def style(hm: "HighlightedMesh", styled: "StyledMesh | str | os.PathLike", *, soft: bool = False,
          threshold: float = 0.5, feather: float = 0.0, max_distance: float = MAX_DISTANCE,
          base: "StyledMesh | str | os.PathLike | None" = None) -> "StyledHighlightedMesh":
    """Keep ``styled`` inside the region of ``hm`` and the input elsewhere.

    Parameters
    ----------
    hm : HighlightedMesh
        The input and its region. A :class:`~edits.styled.StyledHighlightedMesh`
        brings its own look as the base.
    styled : StyledMesh or path
        The stylized mesh: the same vertices, another meshing of the same
        object, or either with a texture (:mod:`edits.layers`).
    soft : bool
        ``w = p`` instead of ``w = [p >= threshold]``.
    threshold : float in [0, 1]
    feather : float
        Width of the ramp across a hard boundary, as a fraction of the
        bounding-box diagonal (0: none).
    max_distance : float
        Refuse ``styled`` when more than 1 % of either surface lies further
        than this (fraction of the diagonal) from the other.
    base : StyledMesh or path, optional
        The input's look when ``hm`` carries none (e.g. ``load_styled(MESH)``);
        default: ``hm``'s own look, else gray.

    Returns
    -------
    StyledHighlightedMesh
        Same faces, vertex order and p. Vertices with ``w = 0`` keep their
        position and colour bit for bit; ``w = 1`` gives the stylized ones.
        The field is dropped when a vertex moved.

    Examples
    --------
    >>> out = style(hm, "cow_brick.ply", feather=0.02)          # doctest: +SKIP
    >>> out.save("cow_brick_head.glb")                            # doctest: +SKIP
    """
    threshold = check_threshold(threshold)
    feather = float(feather)
    if not (np.isfinite(feather) and feather >= 0):
        raise InputError(f"feather must be a non-negative fraction of the diagonal, got {feather:g}")
    if soft and feather > 0:
        raise InputError("feather softens a hard boundary; with soft the blend already follows p")
    styled, base_layer = as_styled(styled), base_layer_of(hm, base, max_distance)
    layer = layer_of(hm.V, hm.F, styled, max_distance)
    # a per-vertex quantity and the weight it gives; in a texture it is interpolated first
    p = hm.p.astype(np.float64)
    if soft:
        quantity, weight = p, lambda q: q
    elif feather > 0:
        width = feather * bbox_diagonal(hm.V)
        quantity = boundary_distance(hm.V, hm.F, p, threshold, limit=width)
        weight = lambda q: _smoothstep(0.5 + q / width)  # noqa: E731
    else:
        quantity, weight = p, lambda q: (q >= threshold).astype(np.float64)
    w = weight(quantity)

    def texel_weights(fid, bary):
        value = weight(np.einsum("kj,kj->k", bary, quantity[hm.F[fid]]))
        return np.stack([1.0 - value, value], axis=1)

    V_out, look = blend(hm.V, hm.F, [base_layer, layer], np.stack([1.0 - w, w], axis=1), texel_weights)
    log.info("style: %d of %d vertices take the style fully, %d partly (%s)", int(np.sum(w == 1)), len(w),
             int(np.sum((w > 0) & (w < 1))), "soft" if soft else (f"feather {feather:g}" if feather else "hard"))
    return styled_result(hm, V_out, hm.p, look, "style")


def as_styled(styled) -> "StyledMesh":
    """A :class:`~edits.styled.StyledMesh` from one or a path (read with ``load_styled``)."""
    from .styled import StyledMesh, load_styled

    return styled if isinstance(styled, StyledMesh) else load_styled(styled)


def base_layer_of(hm: "HighlightedMesh", base, max_distance: float):
    """The base layer: ``base`` (a styled mesh) when given, else ``hm`` with its own look (gray without)."""
    from .styled import StyledHighlightedMesh

    if base is not None:
        return layer_of(hm.V, hm.F, as_styled(base), max_distance, what="base")
    return input_layer(hm.V, hm.look if isinstance(hm, StyledHighlightedMesh) else None)


def styled_result(hm: "HighlightedMesh", V: np.ndarray, p: np.ndarray, look, op: str, field="keep"):
    """The :class:`~edits.styled.StyledHighlightedMesh` an op returns; the field goes when a vertex moved."""
    from .styled import StyledHighlightedMesh

    field = hm.field if field == "keep" else field
    if field is not None and not np.array_equal(V, hm.V):
        log.info("%s: the field describes the unstyled surface, so it is not carried on "
                 "(later edits interpolate p)", op)
        field = None
    return StyledHighlightedMesh(V, hm.F, p, field, look)


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def boundary_distance(V: np.ndarray, F: np.ndarray, p: np.ndarray, threshold: float = 0.5,
                      limit: float = np.inf) -> np.ndarray:
    """Signed distance along the mesh's edges to where p crosses ``threshold``.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    p : (n,) float
    threshold : float
    limit : float
        Distances are computed up to this (mesh units) and capped there.

    Returns
    -------
    (n,) float64
        Positive for ``p >= threshold``, negative outside; ``±limit`` (or
        ``±inf``) where the boundary is further or there is none. On each
        edge that crosses, the boundary point is where linear interpolation
        of p meets the threshold; distances then run along edges (Dijkstra),
        so they are slightly longer than geodesics.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    n = len(V)
    inside = np.asarray(p) >= threshold
    edges = np.sort(np.asarray(F)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    a, b = np.divmod(np.unique(edges[:, 0] * n + edges[:, 1]), n)  # 1-D keys: much faster than unique(axis=0)
    length = np.linalg.norm(V[a] - V[b], axis=1)
    crossing = inside[a] != inside[b]
    if not np.any(crossing):
        return np.where(inside, limit, -limit).astype(np.float64)
    pa, pb = np.asarray(p, np.float64)[a[crossing]], np.asarray(p, np.float64)[b[crossing]]
    t = np.clip((pa - threshold) / (pa - pb), 0.0, 1.0)  # from a towards b
    seed = np.full(n, np.inf)
    np.minimum.at(seed, a[crossing], t * length[crossing])
    np.minimum.at(seed, b[crossing], (1.0 - t) * length[crossing])
    # one extra node joined to each seed vertex by its distance to the boundary point;
    # a tiny floor keeps zero-length joins as edges (sparse graphs drop explicit zeros)
    floor = 1e-12 * max(float(length.max()), 1e-300)
    seeded = np.flatnonzero(np.isfinite(seed))
    rows = np.concatenate([a, np.full(len(seeded), n)])
    cols = np.concatenate([b, seeded])
    weights = np.concatenate([np.maximum(length, floor), np.maximum(seed[seeded], floor)])
    graph = coo_matrix((weights, (rows, cols)), shape=(n + 1, n + 1)).tocsr()
    distance = dijkstra(graph, directed=False, indices=n, limit=limit)[:n]
    distance = np.minimum(distance, limit)
    return np.where(inside, distance, -distance)


def _add_arguments(parser) -> None:
    parser.add_argument("--style", required=True, metavar="STYLED",
                        help="the stylized mesh: same vertices (hl stylize's RUN/styled.ply, Text2Mesh), another "
                             "meshing of the same object, or a textured OBJ/GLB")
    parser.add_argument("--soft", action="store_true", help="blend by p instead of thresholding")
    parser.add_argument("--feather", type=float, default=0.0, metavar="R",
                        help="soften the hard boundary over a width R (fraction of the bounding-box diagonal; "
                             "default 0)")
    parser.add_argument("--threshold", type=float, default=0.5, metavar="T",
                        help="hard mode: the region is p >= this (default %(default)s)")
    add_max_distance_option(parser)


def _apply(hm, args):
    return style(hm, args.style, soft=args.soft, threshold=args.threshold, feather=args.feather,
                 max_distance=args.max_distance)


PLUGIN = EditPlugin(
    name="style",
    summary="keep a stylized version of the mesh (colours, displacement, texture; hl stylize makes one) only in "
            "the region",
    add_arguments=_add_arguments,
    apply=_apply,
    description="Blend the input with a stylized version of it (--style STYLED: Text2Mesh's same-vertex output, "
                "another meshing of the same object, or a textured OBJ/GLB; the form is detected and logged): "
                "V + w*(V_styled - V) and w*c_styled + (1-w)*c_base, with w = [p >= T], p (--soft), or a "
                "hard boundary ramped over --feather R. c_base is MESH's own colours or texture (gray without). "
                "Shared UVs are blended texel by texel and written as a texture (OBJ+MTL+PNG, GLB).",
    uses_look=True,
)
