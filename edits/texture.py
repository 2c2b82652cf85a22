"""UV atlas arithmetic: sample a texture, rasterise triangles into an atlas, split vertices at seams.

Conventions (those of OBJ, and of trimesh, which flips glTF's on load):
``uv`` (k, 2) float64 with u to the right and v *up*, so ``(0, 0)`` is the
image's bottom-left corner and image row 0 is ``v = 1``. Texel ``(row, col)``
of an ``(H, W)`` image has its centre at ``u = (col + 0.5) / W``,
``v = 1 - (row + 0.5) / H``. Textures are ``(H, W, 3)`` uint8 RGB; colours
are float64 in [0, 1].
"""

from __future__ import annotations

import numpy as np

#: Candidate (texel, face) pairs examined at once while rasterising (bounds the memory used).
CHUNK = 4_000_000


def texel_coordinates(uv: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (row, col) of ``uv`` (k, 2) in an ``(height, width)`` image; texel centres are integers."""
    uv = np.asarray(uv, dtype=np.float64)
    return (1.0 - uv[:, 1]) * height - 0.5, uv[:, 0] * width - 0.5


def sample_texture(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear lookup with wrap-around (OBJ's default ``repeat``).

    Parameters
    ----------
    image : (H, W, 3) uint8
    uv : (k, 2) float64

    Returns
    -------
    (k, 3) float64 in [0, 1]
        At a texel centre this is exactly that texel's value.
    """
    image = np.asarray(image)
    height, width = image.shape[:2]
    row, col = texel_coordinates(uv, height, width)
    r0, c0 = np.floor(row), np.floor(col)
    fr, fc = (row - r0)[:, None], (col - c0)[:, None]
    r0, c0 = r0.astype(np.int64), c0.astype(np.int64)
    r1, c1 = (r0 + 1) % height, (c0 + 1) % width
    r0, c0 = r0 % height, c0 % width
    img = image.astype(np.float64) / 255.0
    top = img[r0, c0] * (1 - fc) + img[r0, c1] * fc
    bottom = img[r1, c0] * (1 - fc) + img[r1, c1] * fc
    return top * (1 - fr) + bottom * fr


def rasterize_uv(uv_corners: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which triangle covers each texel centre, and where.

    Parameters
    ----------
    uv_corners : (m, 3, 2) float64
        The UVs of each face's three corners, in [0, 1].
    height, width : int
        Atlas size in texels.

    Returns
    -------
    texels : (k,) int64
        Row-major indices of the covered texels (``row * width + col``).
    fid : (k,) int64
        Face covering each of them (where UV triangles overlap, the one
        with the highest index).
    bary : (k, 3) float64
        Barycentric coordinates of the texel centre in that face.
    """
    uv_corners = np.asarray(uv_corners, dtype=np.float64)
    m = len(uv_corners)
    row, col = texel_coordinates(uv_corners.reshape(-1, 2), height, width)
    row, col = row.reshape(m, 3), col.reshape(m, 3)
    r_lo = np.clip(np.ceil(row.min(1)), 0, height - 1).astype(np.int64)
    r_hi = np.clip(np.floor(row.max(1)), 0, height - 1).astype(np.int64)
    c_lo = np.clip(np.ceil(col.min(1)), 0, width - 1).astype(np.int64)
    c_hi = np.clip(np.floor(col.max(1)), 0, width - 1).astype(np.int64)
    n_rows, n_cols = r_hi - r_lo + 1, c_hi - c_lo + 1
    # twice the signed area in texel space; degenerate UV triangles cover nothing
    area = (col[:, 1] - col[:, 0]) * (row[:, 2] - row[:, 0]) - (col[:, 2] - col[:, 0]) * (row[:, 1] - row[:, 0])
    count = np.where((n_rows > 0) & (n_cols > 0) & (np.abs(area) > 1e-12), n_rows * n_cols, 0)
    texel_of = np.full(height * width, -1, dtype=np.int64)  # latest face seen per texel
    bary_of = np.zeros((height * width, 3), dtype=np.float64)
    ends = np.cumsum(count)
    start = 0
    while start < m:
        # the faces whose candidates fit into one chunk (at least one face)
        base = ends[start - 1] if start else 0
        stop = max(int(np.searchsorted(ends, base + CHUNK, side="right")), start + 1)
        faces = np.arange(start, stop)
        faces = faces[count[faces] > 0]
        start = stop
        if len(faces) == 0:
            continue
        per = count[faces]
        fid = np.repeat(faces, per)
        offset = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)
        r = r_lo[fid] + offset // n_cols[fid]
        c = c_lo[fid] + offset % n_cols[fid]
        b = _barycentric(row[fid], col[fid], r.astype(np.float64), c.astype(np.float64), area[fid])
        inside = np.all(b >= -1e-9, axis=1)
        texel = r[inside] * width + c[inside]
        texel_of[texel] = fid[inside]  # fids ascend, so the last write is the highest face index
        bary_of[texel] = b[inside]
    texels = np.flatnonzero(texel_of >= 0)
    bary = np.clip(bary_of[texels], 0.0, None)
    return texels, texel_of[texels], bary / bary.sum(axis=1, keepdims=True)


def _barycentric(row, col, r, c, area):
    """Barycentric coordinates of points (r, c) in triangles given by (k, 3) corner rows/cols."""
    def edge(i, j):  # twice the signed area of (corner i, corner j, point)
        return (col[:, j] - col[:, i]) * (r - row[:, i]) - (c - col[:, i]) * (row[:, j] - row[:, i])

    return np.stack([edge(1, 2), edge(2, 0), edge(0, 1)], axis=1) / area[:, None]


def nearest_covered(covered: np.ndarray, height: int, width: int) -> np.ndarray:
    """For every texel, the row-major index of the nearest covered texel (Euclidean).

    Filling the atlas's empty gutter from its neighbours keeps a seam from
    showing the gutter's colour when a viewer filters or mip-maps the texture.

    Parameters
    ----------
    covered : (k,) int64
        Row-major indices of the covered texels (non-empty).

    Returns
    -------
    (height * width,) int64
    """
    from scipy.ndimage import distance_transform_edt

    empty = np.ones(height * width, dtype=bool)
    empty[covered] = False
    if not empty.any():
        return np.arange(height * width)
    _, (rows, cols) = distance_transform_edt(empty.reshape(height, width), return_indices=True)
    return (rows * width + cols).ravel()


def split_vertices(F: np.ndarray, corner_key: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One vertex per distinct (vertex, key) pair: what formats with one attribute per vertex need.

    GLB holds one UV per vertex, so a vertex on a texture seam (two UVs)
    becomes two; a vertex on a colour boundary (two corner colours) too.
    Each vertex keeps its index for the key of its first corner; the extra
    copies come after the ``n_vertices`` originals, so output vertex ``i``
    is input vertex ``i`` for every ``i < n_vertices``.

    Parameters
    ----------
    F : (m, 3) int64
    corner_key : (m, 3) int64
        The attribute of each face corner (a UV index, a colour id).
    n_vertices : int

    Returns
    -------
    vertex : (n',) int64
        Input vertex of each output vertex.
    key : (n',) int64
        Key of each output vertex (-1 for vertices that no face uses).
    F_split : (m, 3) int64
    """
    vertex_of_corner = np.asarray(F, np.int64).ravel()
    key_of_corner = np.asarray(corner_key, np.int64).ravel()
    # (vertex, key) pairs as 1-D keys, in the same order: much faster than np.unique(axis=0)
    low = int(key_of_corner.min()) if len(key_of_corner) else 0
    span = int(key_of_corner.max()) - low + 1 if len(key_of_corner) else 1
    codes, first, inverse = np.unique(vertex_of_corner * span + (key_of_corner - low),
                                      return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    unique = np.stack(np.divmod(codes, span), axis=1)
    unique[:, 1] += low
    # the pair met first (in corner order) for each vertex keeps the vertex's own index
    order = np.argsort(first, kind="stable")
    is_first = np.zeros(len(unique), dtype=bool)
    _, first_of_vertex = np.unique(unique[order, 0], return_index=True)
    is_first[order[first_of_vertex]] = True
    index = np.empty(len(unique), dtype=np.int64)
    index[is_first] = unique[is_first, 0]
    extra = np.flatnonzero(~is_first)
    extra = extra[np.argsort(first[extra], kind="stable")]
    index[extra] = n_vertices + np.arange(len(extra))
    vertex = np.arange(n_vertices + len(extra), dtype=np.int64)
    key = np.full(len(vertex), -1, dtype=np.int64)
    vertex[index] = unique[:, 0]
    key[index] = unique[:, 1]
    return vertex, key, index[inverse].reshape(-1, 3)
