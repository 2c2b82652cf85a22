"""Where the field is evaluated during optimisation, and how pixels read it.

Evaluating the MLP at every vertex each iteration (the official code) costs
more than CLIP once a mesh has more than a few thousand vertices. The field
has no positional encoding, so it is smooth; the loop therefore evaluates
it only at *anchors* and interpolates:

* meshes with at most ``budget`` vertices: the anchors are the vertices and
  a pixel reads its face's three vertices with its barycentric weights
  (exact; the loop still only evaluates the vertices the sampled views see);
* larger meshes: about ``budget`` anchors spread evenly over the surface
  (one vertex per occupied voxel), and a pixel reads its ``k`` nearest
  anchors with Gaussian weights.

The voxel clustering and the weighting are written here; scipy's cKDTree
does the neighbour search.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Anchors a pixel reads in the approximate mode.
K_NEAREST = 4


@dataclass
class Anchors:
    """Evaluation points of the field.

    Attributes
    ----------
    points : (M, 3) float32
        Positions in the normalised frame.
    exact : bool
        True when the anchors are the mesh vertices themselves.
    spacing : float
        Typical distance between neighbouring anchors (0 when exact).
    """

    points: np.ndarray
    exact: bool
    spacing: float = 0.0
    _tree: object = None

    def pixel_weights(self, F: np.ndarray, fid: np.ndarray, bary: np.ndarray,
                      points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which anchors each pixel reads and with what weights.

        Parameters
        ----------
        F : (m, 3) int64
        fid : (k,) int64
            Face seen by each pixel.
        bary : (k, 3) float32
            Barycentric coordinates of the hit.
        points : (k, 3) float32
            Hit positions.

        Returns
        -------
        index : (k, A) int64
            Anchor ids.
        weight : (k, A) float32
            Non-negative, summing to 1 per pixel.
        """
        if self.exact:
            return F[fid], bary.astype(np.float32)
        return self.point_weights(points)

    def point_weights(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ``k`` nearest anchors of each point (k, 3) and their Gaussian weights (approximate mode).

        Returns index (k, A) int64 and weight (k, A) float32, rows summing to 1
        (as :meth:`pixel_weights` reads a pixel; a stylization reads its vertices so).
        """
        if self._tree is None:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self.points)
        # on every core: each point's query is independent, so the result is the same
        dist, index = self._tree.query(points, k=min(K_NEAREST, len(self.points)), workers=-1)
        dist, index = dist.reshape(len(points), -1), index.reshape(len(points), -1)
        weight = np.exp(-0.5 * (dist / self.spacing) ** 2)
        weight /= np.maximum(weight.sum(axis=1, keepdims=True), 1e-12)
        return index.astype(np.int64), weight.astype(np.float32)


def build_anchors(V: np.ndarray, F: np.ndarray, budget: int | None) -> Anchors:
    """Choose anchors for a mesh with vertices ``V`` (n, 3) in the normalised frame.

    ``budget=None`` or ``n <= budget`` gives the exact vertex anchors.
    """
    V = np.asarray(V, np.float64)
    if budget is None or len(V) <= budget:
        return Anchors(V.astype(np.float32), exact=True)
    used = np.unique(F)
    P = V[used]
    lo, hi = 1e-4, float(np.ptp(P, axis=0).max())
    cell = None
    for _ in range(30):  # bisect the voxel size until about `budget` cells are occupied
        mid = np.sqrt(lo * hi)
        n_cells = len(np.unique(voxel_keys(P, mid)))
        if n_cells > budget:
            lo = mid
        else:
            hi, cell = mid, mid
        if hi / lo < 1.02:
            break
    cell = cell or hi
    _, inverse = np.unique(voxel_keys(P, cell), return_inverse=True)
    inverse = inverse.ravel()
    n_cells = inverse.max() + 1
    means = np.zeros((n_cells, 3))
    np.add.at(means, inverse, P)
    means /= np.bincount(inverse, minlength=n_cells)[:, None]
    # the anchor of a cell is its vertex nearest the cell mean, so anchors lie on the surface
    d = np.linalg.norm(P - means[inverse], axis=1)
    order = np.lexsort((d, inverse))
    first = order[np.r_[0, np.flatnonzero(np.diff(inverse[order])) + 1]]
    return Anchors(P[first].astype(np.float32), exact=False, spacing=float(cell))


def voxel_keys(P: np.ndarray, cell: float) -> np.ndarray:
    """One int64 per point (n, 3) naming its voxel of side ``cell``, ordered as the voxels' (x, y, z) indices.

    The same cells, in the same order, as ``np.unique`` of the (n, 3) integer voxel indices along
    ``axis=0``, whose row sort costs seconds on a million points; sorting one integer per point
    does not. Falls back to the rows' ranks when the grid has too many cells for one int64.
    """
    ijk = np.floor(P / cell).astype(np.int64)
    ijk -= ijk.min(axis=0)
    size = ijk.max(axis=0) + 1
    if float(np.prod(size.astype(np.float64))) < 2.0 ** 62:
        return (ijk[:, 0] * size[1] + ijk[:, 1]) * size[2] + ijk[:, 2]
    return np.unique(ijk, axis=0, return_inverse=True)[1].ravel().astype(np.int64)
