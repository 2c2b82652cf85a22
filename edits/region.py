"""Which vertices an edit acts on, and lengths relative to the mesh's size.

Hard edits act on the region ``p >= threshold``; soft edits weight by ``p``.
Lengths given to edits are fractions of the bounding-box diagonal unless
the caller says they are absolute (mesh units).
"""

from __future__ import annotations

import numpy as np

from hl.errors import InputError


def check_threshold(threshold: float) -> float:
    """Return ``threshold`` as a float, or raise :class:`InputError` outside [0, 1]."""
    threshold = float(threshold)
    if not (0.0 <= threshold <= 1.0):
        raise InputError(f"threshold must lie in [0, 1], got {threshold:g}")
    return threshold


def region_mask(p: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """(n,) bool: vertices with ``p >= threshold``.

    Parameters
    ----------
    p : (n,) float32
    threshold : float in [0, 1]
    """
    return np.asarray(p) >= check_threshold(threshold)


def bbox_diagonal(V: np.ndarray) -> float:
    """Length of the axis-aligned bounding box diagonal of ``V`` (n, 3)."""
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def to_mesh_units(value, V: np.ndarray, absolute: bool, what: str = "length") -> np.ndarray | float:
    """A length (or vector) in mesh units.

    Parameters
    ----------
    value : float or (3,) array_like
        A fraction of the bounding-box diagonal, or mesh units if ``absolute``.
    V : (n, 3) float64
        The mesh, for its diagonal.
    absolute : bool
    what : str
        Named in error messages.

    Returns
    -------
    float or (3,) float64
    """
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be finite, got {value}")
    scaled = arr if absolute else arr * bbox_diagonal(V)
    return float(scaled) if scaled.ndim == 0 else scaled
