"""A stylization as a layer on the input mesh, and the weighted blend of layers.

``style`` and ``compose`` both work in two steps: each stylized mesh
becomes a :class:`Layer` on MESH (a target position per MESH vertex and a
look on MESH's faces), then :func:`blend` mixes the layers with weights
that come from the region(s). How a stylized mesh becomes a layer depends on
what it is, told apart automatically and logged:

1. **same vertices, same faces** (what Text2Mesh writes): the layer is the
   stylized mesh itself: positions, colours, texture and UVs, exactly. Also
   when only the faces are the same, in the same order, and the vertices are
   numbered otherwise (a GLB split at its texture seams and the OBJ it came
   from): positions go through the face corners, colours to the corners.
2. **another meshing of the same object** (stylizers often subdivide or
   remesh first): each MESH vertex goes to the closest point of the
   stylized surface (libigl AABB), and takes the colour there (barycentric;
   a texture is looked up at the interpolated UV) — the way ``transfer``
   carries p.
3. **a texture**: a layer whose look is a texture on MESH's faces (form 1,
   or the input's own texture) gives the blend a UV atlas, and the blend
   then happens texel by texel in that atlas (:func:`blend`), so the style's
   detail is kept. A textured mesh of form 2 is sampled into vertex colours.

A stylized mesh that is evidently not the same object (more than 1 % of the
points of either surface further than ``max_distance`` from the other) is
refused with the distances measured.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from hl.errors import InputError

from .look import Look
from .region import bbox_diagonal

if TYPE_CHECKING:
    from .styled import StyledMesh

log = logging.getLogger("edits")

#: Default ``max_distance``: fraction of MESH's bounding-box diagonal (Text2Mesh's
#: displacements stay below about 3 %).
MAX_DISTANCE = 0.05
#: Share of points allowed beyond ``max_distance`` (a few spikes of a style are fine).
MAX_FAR_SHARE = 0.01


def add_max_distance_option(parser, what: str = "STYLED") -> None:
    """``--max-distance D`` (for ``style`` and ``compose``)."""
    parser.add_argument("--max-distance", type=float, default=MAX_DISTANCE, metavar="D",
                        help=f"refuse {what} when more than 1%% of either surface is further than D (fraction of "
                             "the diagonal) from the other (default %(default)s)")


@dataclass
class Layer:
    """A look and a shape for every vertex of MESH.

    Attributes
    ----------
    name : str
        For messages (the file it came from).
    V : (n, 3) float64
        Where each MESH vertex goes in this layer.
    look : Look
        On MESH's faces.
    """

    name: str
    V: np.ndarray
    look: Look


def input_layer(V: np.ndarray, look: Look | None) -> Layer:
    """MESH itself as a layer (its own positions and look)."""
    return Layer("the input", V, look or Look())


def layer_of(V: np.ndarray, F: np.ndarray, styled: "StyledMesh", max_distance: float = MAX_DISTANCE,
             what: str = "style") -> Layer:
    """``styled`` on the mesh ``(V, F)`` (module docstring: forms 1 and 2).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    styled : StyledMesh
    max_distance : float
        Fraction of the bounding-box diagonal of ``V``.
    what : str
        Named in the log line ("style", "style 2", "base").

    Raises
    ------
    InputError
        ``styled`` does not lie on (a displaced version of) the same surface.
    """
    from .carry import closest_points

    max_distance = float(max_distance)
    if not (max_distance > 0 and np.isfinite(max_distance)):
        raise InputError(f"max_distance must be a positive fraction of the diagonal, got {max_distance:g}")
    diag = bbox_diagonal(V)
    limit = max_distance * diag
    if len(styled.V) == len(V) and np.array_equal(styled.F, F):
        moved = np.linalg.norm(styled.V - V, axis=1)
        _check_fit(styled, [("of its vertices lie", "from the input's", moved)], limit, diag, max_distance, len(V))
        log.info("%s: %s has the input's vertices and faces (same order): blended per vertex%s", what,
                 styled.name, "; its texture texel by texel" if styled.look.kind == "texture" else "")
        return Layer(styled.name, styled.V, styled.look)
    positions = _through_the_faces(V, F, styled, 1e-9 * diag)
    if positions is not None:
        moved = np.linalg.norm(positions - V, axis=1)
        _check_fit(styled, [("of its vertices lie", "from the input's", moved)], limit, diag, max_distance, len(V))
        log.info("%s: %s has the input's faces in the same order, its %d vertices indexed otherwise than the "
                 "input's %d (e.g. split at texture seams): blended per vertex%s", what, styled.name,
                 len(styled.V), len(V), "; its texture texel by texel" if styled.look.kind == "texture" else "")
        return Layer(styled.name, positions, _per_face(styled.look, styled.F))
    squared, fid, bary = closest_points(styled.V, styled.F, V)
    back, _, _ = closest_points(V, F, styled.V)
    _check_fit(styled, [("of the input's vertices lie", "from its surface", np.sqrt(squared)),
                        ("of its vertices lie", "from the input's surface", np.sqrt(back))],
               limit, diag, max_distance, len(V))
    positions = np.einsum("kj,kjc->kc", bary, styled.V[styled.F[fid]])
    colors = np.clip(styled.look.colors_at(styled.F, fid, bary), 0.0, 1.0)
    log.info("%s: %s is another meshing (%d vertices, %d faces; the input has %d, %d; surfaces within "
             "%.2g%% of the diagonal): shape and %s carried to the input's vertices at the closest point "
             "of its surface%s", what, styled.name, len(styled.V), len(styled.F), len(V), len(F),
             100 * float(np.sqrt(squared).max()) / diag, styled.look.describe(),
             " (texture sampled into vertex colours)" if styled.look.kind == "texture" else "")
    return Layer(styled.name, positions, Look(vertex_colors=colors))


def _through_the_faces(V: np.ndarray, F: np.ndarray, styled: "StyledMesh", tol: float) -> np.ndarray | None:
    """Where each input vertex goes when ``styled`` has the input's faces in the same order but numbers its
    vertices otherwise (a GLB split at its seams and the OBJ it came from): (n, 3), or None when the
    corners of one input vertex do not all land on one point."""
    if len(styled.F) != len(F):
        return None
    corners = styled.V[styled.F].reshape(-1, 3)
    first = np.full(len(V), -1, dtype=np.int64)
    first[F.ravel()[::-1]] = np.arange(len(corners))[::-1]  # the first corner of each vertex
    positions = V.copy()                                     # vertices no face uses stay where they are
    used = first >= 0
    positions[used] = corners[first[used]]
    if np.abs(corners - positions[F.ravel()]).max() > tol:
        return None
    return positions


def _per_face(look: Look, F: np.ndarray) -> Look:
    """``look`` of a mesh with faces ``F``, moved onto another mesh with the same faces (texture and UVs are
    per face already; colours go to the face corners)."""
    if look.kind == "texture":
        return Look(texture=look.texture, uv=look.uv, uv_faces=look.uv_faces)
    if look.kind == "gray":
        return Look(uv=look.uv, uv_faces=look.uv_faces)
    return Look(corner_colors=look.corner_rgb(F), uv=look.uv, uv_faces=look.uv_faces)


def _check_fit(styled: "StyledMesh", distances, limit: float, diag: float, max_distance: float, n: int) -> None:
    for which, where, d in distances:
        far = float(np.mean(d > limit)) if len(d) else 0.0
        if far > MAX_FAR_SHARE:
            counts = f"; it has {len(styled.V)} vertices, the input {n}" if len(styled.V) != n else ""
            raise InputError(
                f"{styled.name}: not a stylization of the input mesh: {100 * far:.0f}% {which} more than "
                f"{100 * max_distance:g}% of the bounding-box diagonal {where} (up to "
                f"{100 * float(d.max()) / diag:.1f}%){counts}; is it the same object, in the same "
                f"coordinates? (--max-distance sets the limit)")


# ------------------------------------------------------------------ blending

#: Corner UVs may overshoot [0, 1] by this much and still count as inside the atlas.
UV_SLACK = 1e-6


def blend(V: np.ndarray, F: np.ndarray, layers: list[Layer], vertex_weights: np.ndarray,
          texel_weights: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
          corner_weights: np.ndarray | None = None) -> tuple[np.ndarray, Look]:
    """Mix layers: positions per vertex, colours per vertex, per corner or per texel.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    layers : list of L Layer
        Layer 0 is the base; the others are styles, in order of preference
        for the atlas.
    vertex_weights : (n, L) float64
        Non-negative, each row summing to 1. A row with a single 1 takes
        that layer's position and colour exactly (bit for bit).
    texel_weights : callable(fid (k,), bary (k, 3)) -> (k, L), optional
        Weights at surface points, for the texture-space blend (default:
        ``vertex_weights`` interpolated).
    corner_weights : (m, 3, L) float64, optional
        Weights per face corner; with them (and no atlas), colours are
        written per corner, so they may jump from one face to the next.

    Returns
    -------
    V_out : (n, 3) float64
    look : Look
        A texture in the atlas of the first style layer that has a texture
        on MESH's faces (else the base's); otherwise corner colours (when
        ``corner_weights`` or a layer has them), else vertex colours.
    """
    W = np.asarray(vertex_weights, dtype=np.float64)
    V_out = _mix_rows([layer.V for layer in layers], W)
    atlas = _atlas_layer(layers)
    if atlas is not None:
        if texel_weights is None:
            def texel_weights(fid, bary):
                return np.einsum("kj,kjl->kl", bary, W[F[fid]])
        return V_out, _blend_texels(F, layers, atlas, texel_weights)
    if corner_weights is not None or any(layer.look.kind == "corner" for layer in layers):
        Wc = W[F] if corner_weights is None else np.asarray(corner_weights, dtype=np.float64)
        corners = _mix_rows([layer.look.corner_rgb(F).reshape(-1, 3) for layer in layers], Wc.reshape(-1, len(layers)))
        return V_out, Look(corner_colors=corners.reshape(-1, 3, 3), **_base_uv(layers))
    colors = _mix_rows([layer.look.vertex_rgb(F, len(V)) for layer in layers], W)
    return V_out, Look(vertex_colors=colors, **_base_uv(layers))


def _mix_rows(values: list[np.ndarray], W: np.ndarray) -> np.ndarray:
    """``sum_l W[:, l] * values[l]``; rows with one weight of 1 copy that layer's row exactly."""
    hot = W.max(axis=1) == 1.0
    pick = np.argmax(W, axis=1)
    out = np.empty_like(values[0], dtype=np.float64)
    for l, value in enumerate(values):
        rows = hot & (pick == l)
        out[rows] = value[rows]
    mixed = ~hot
    if np.any(mixed):
        out[mixed] = sum(W[mixed, l, None] * value[mixed] for l, value in enumerate(values))
    return out


def _base_uv(layers: list[Layer]) -> dict:
    base = layers[0].look
    return dict(uv=base.uv, uv_faces=base.uv_faces) if base.has_uv else {}


def _atlas_layer(layers: list[Layer]) -> Layer | None:
    """The layer whose texture the blend is drawn into: styles first, then the base."""
    for layer in [*layers[1:], layers[0]]:
        if layer.look.kind != "texture":
            continue
        uv = layer.look.corner_uv()
        if uv.min() < -UV_SLACK or uv.max() > 1 + UV_SLACK:
            log.info("%s: its UVs leave [0, 1] (a tiled texture), so it cannot be blended texel by texel: "
                     "sampled into colours instead", layer.name)
            continue
        return layer
    return None


def _shares_atlas(layer: Layer, atlas: Layer) -> bool:
    """True when ``layer``'s texture is drawn on the same UVs (to a thousandth of a texel: glTF keeps
    float32) at the same size as ``atlas``'s."""
    look, ref = layer.look, atlas.look
    return (look.kind == "texture" and look.texture.shape == ref.texture.shape
            and np.allclose(look.corner_uv(), ref.corner_uv(), rtol=0, atol=1e-3 / max(ref.texture.shape[:2])))


def _blend_texels(F, layers: list[Layer], atlas: Layer, texel_weights) -> Look:
    from .texture import nearest_covered, rasterize_uv

    height, width = atlas.look.texture.shape[:2]
    texels, fid, bary = rasterize_uv(atlas.look.corner_uv(), height, width)
    if len(texels) == 0:
        raise InputError(f"{atlas.name}: its UV triangles cover no texel of its {width}×{height} texture")
    nearest = nearest_covered(texels, height, width)
    slot = np.full(height * width, -1, dtype=np.int64)
    slot[texels] = np.arange(len(texels))
    source = slot[nearest]  # every texel reads the weights (and resampled colours) of a covered one
    W = np.asarray(texel_weights(fid, bary), dtype=np.float64)[source]
    out = None
    others = []
    for l, layer in enumerate(layers):
        if _shares_atlas(layer, atlas):  # its own texels, gutter included: exact where it has weight 1
            colors = layer.look.texture.reshape(-1, 3).astype(np.float64) / 255.0
        else:
            colors = np.clip(layer.look.colors_at(F, fid, bary), 0.0, 1.0)[source]
            others.append(layer.name)
        term = W[:, l, None] * colors
        out = term if out is None else out + term
    log.info("texture space: blended texel by texel in the %d×%d atlas of %s (%d texels covered)%s",
             width, height, atlas.name, len(texels),
             f"; {', '.join(others)} drawn into it" if others else "")
    image = np.round(np.clip(out, 0.0, 1.0) * 255).astype(np.uint8).reshape(height, width, 3)
    return Look(texture=image, uv=atlas.look.uv, uv_faces=atlas.look.uv_faces)
