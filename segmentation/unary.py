"""From per-vertex class probabilities to the graph cut's data term.

The highlighter localises each class on its own, so the K maps are
independent probabilities (they need not sum to one). Per face:

1. **face probability** = mean of the face's three vertex values, i.e. the
   linear interpolant of p at the face's centroid (what the renderer shows
   at the middle of the face). The mean is used rather than the minimum or
   maximum so that a single noisy vertex moves a face only by a third.
2. optional **"none" class** with probability ``1 - max_k p_k``: after
   normalisation it wins exactly where no class reaches 0.5, which is the
   paper's single-class mask threshold.
3. **normalise** across classes (a face no class claims at all gets the
   uniform distribution).
4. **data cost** ``-log(max(q, clamp))`` times the face's share of the
   surface area, so the energy does not depend on how finely the surface is
   meshed. The clamp bounds the cost of disagreeing with a confident map;
   its default, half of the uniform probability (``0.5 / K``), was the most
   robust to flipped and missing predictions in the calibration
   (``benchmarks/eval_segmentation.py``) at no cost on clean ones: a face
   then pays the full price for any label that its maps rate clearly below
   chance, so a few noisy faces cannot outvote their neighbours.
"""

from __future__ import annotations

import numpy as np

from hl.errors import InputError

#: Default floor on normalised probabilities, as a share of the uniform probability 1 / K.
CLAMP_SHARE = 0.5
NONE_NAME = "none"


def stack_probabilities(maps, n_vertices: int, names=None) -> np.ndarray:
    """Check K per-vertex maps and stack them into one (n, K) float32 array.

    Parameters
    ----------
    maps : sequence of (n,) array_like, or one (n, K) array_like
    n_vertices : int
    names : sequence of str, optional
        Named in error messages.

    Returns
    -------
    (n, K) float32 in [0, 1]
    """
    from hl.probabilities import validate_probabilities

    if isinstance(maps, np.ndarray) and maps.ndim == 2:
        if maps.shape[0] != n_vertices:
            raise InputError(f"class probabilities have {maps.shape[0]} rows but the mesh has {n_vertices} vertices")
        maps = [maps[:, k] for k in range(maps.shape[1])]
    maps = list(maps)
    if not maps:
        raise InputError("no class probabilities given")
    names = list(names) if names is not None else [f"class {k}" for k in range(len(maps))]
    cols = [validate_probabilities(p, n_vertices, source=str(name)) for p, name in zip(maps, names)]
    return np.stack(cols, axis=1)


def face_probabilities(F: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Per-face class probabilities: mean of each face's vertex values.

    Parameters
    ----------
    F : (m, 3) int64
    P : (n, K) float

    Returns
    -------
    (m, K) float64
    """
    P = np.asarray(P, dtype=np.float64)
    return (P[F[:, 0]] + P[F[:, 1]] + P[F[:, 2]]) / 3.0


def with_none_class(Q: np.ndarray) -> np.ndarray:
    """Append the "none" column ``1 - max_k q_k`` to (m, K) probabilities -> (m, K + 1)."""
    Q = np.asarray(Q, dtype=np.float64)
    return np.concatenate([Q, 1.0 - Q.max(axis=1, keepdims=True)], axis=1)


def normalize_rows(Q: np.ndarray) -> np.ndarray:
    """Rows scaled to sum to one; all-zero rows become uniform. (m, K) float64."""
    Q = np.asarray(Q, dtype=np.float64)
    total = Q.sum(axis=1, keepdims=True)
    K = Q.shape[1]
    return np.where(total > 0, Q / np.where(total > 0, total, 1.0), 1.0 / K)


def default_clamp(n_classes: int) -> float:
    """``CLAMP_SHARE / K``: the default probability floor for K classes."""
    return CLAMP_SHARE / max(int(n_classes), 1)


def data_costs(Q: np.ndarray, area: np.ndarray, clamp: float | None = None) -> np.ndarray:
    """Area-weighted negative log-likelihood of each label.

    Parameters
    ----------
    Q : (m, K) float
        Normalised per-face class probabilities.
    area : (m,) float
        Face areas (any unit; scaled to shares of the total here).
    clamp : float, optional
        Probabilities below it count as ``clamp``; default ``0.5 / K``.

    Returns
    -------
    (m, K) float64, >= 0
    """
    if clamp is None:
        clamp = default_clamp(np.shape(Q)[1])
    if not 0 < clamp < 1:
        raise InputError(f"clamp must lie in (0, 1), got {clamp}")
    area = np.asarray(area, dtype=np.float64)
    total = area.sum()
    share = area / total if total > 0 else np.full(len(area), 1.0 / max(len(area), 1))
    return -np.log(np.maximum(np.asarray(Q, dtype=np.float64), clamp)) * share[:, None]
