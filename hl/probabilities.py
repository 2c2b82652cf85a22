"""Reading and checking per-vertex probability arrays."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import InputError


def validate_probabilities(p, n_vertices: int | None = None, source: str = "probabilities") -> np.ndarray:
    """Check a per-vertex probability array and return it as float32.

    Parameters
    ----------
    p : (n,) array_like of float
    n_vertices : int, optional
        Required length.
    source : str
        Named in error messages.

    Returns
    -------
    (n,) float32 in [0, 1]
    """
    p = np.asarray(p)
    if p.dtype == object or not (np.issubdtype(p.dtype, np.floating) or np.issubdtype(p.dtype, np.integer)
                                 or p.dtype == np.bool_):
        raise InputError(f"{source}: expected numbers, got dtype {p.dtype}")
    if p.ndim == 2 and p.shape[1] == 1:
        p = p[:, 0]
    if p.ndim != 1:
        raise InputError(f"{source}: expected one value per vertex (shape (n,)), got shape {p.shape}")
    if n_vertices is not None and len(p) != n_vertices:
        raise InputError(f"{source}: has {len(p)} values but the mesh has {n_vertices} vertices")
    p = p.astype(np.float32)
    if not np.all(np.isfinite(p)):
        raise InputError(f"{source}: contains NaN or infinite values")
    if p.size and (p.min() < 0 or p.max() > 1):
        raise InputError(f"{source}: values must lie in [0, 1] (found {p.min():.4g}..{p.max():.4g})")
    return p


def load_probabilities(path: str | os.PathLike, n_vertices: int | None = None) -> np.ndarray:
    """Read a ``.npy`` of per-vertex probabilities (never unpickles).

    Returns
    -------
    (n,) float32 in [0, 1]
    """
    from .mesh import check_input_file

    path = check_input_file(path, extensions=(".npy",), what="probabilities")
    try:
        p = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(f"{path}: not a readable .npy array ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    if not isinstance(p, np.ndarray):
        raise InputError(f"{path}: expected one array, found an archive")
    return validate_probabilities(p, n_vertices, source=str(path))


def save_probabilities(path: str | os.PathLike, p: np.ndarray) -> None:
    """Write ``p`` as float32 ``.npy``, atomically."""
    from .atomic import atomic_path

    with atomic_path(path) as tmp:
        np.save(tmp, np.asarray(p, dtype=np.float32))
