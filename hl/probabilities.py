"""Reading and checking per-vertex probability arrays."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import InputError

#: dtype kinds accepted as probabilities: bool, signed and unsigned integers, floats.
NUMERIC_KINDS = "biuf"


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
    try:
        p = np.asarray(p)
    except (TypeError, ValueError):
        raise InputError(f"{source}: expected one number per vertex") from None
    if p.dtype.kind not in NUMERIC_KINDS:
        raise InputError(f"{source}: expected numbers, got dtype {p.dtype}")
    if p.ndim == 2 and p.shape[1] == 1:
        p = p[:, 0]
    if p.ndim != 1:
        raise InputError(f"{source}: expected one value per vertex (shape (n,)), got shape {p.shape}")
    if n_vertices is not None and len(p) != n_vertices:
        raise InputError(f"{source}: has {len(p)} values but the mesh has {n_vertices} vertices")
    p = p.astype(np.float64)  # check before narrowing: 1e300 must not become inf, nor 1 + 1e-9 pass as 1
    if not np.all(np.isfinite(p)):
        raise InputError(f"{source}: contains NaN or infinite values")
    if p.size and (p.min() < 0 or p.max() > 1):
        raise InputError(f"{source}: values must lie in [0, 1] (found {p.min():.4g}..{p.max():.4g})")
    return p.astype(np.float32)


def load_probabilities(path: str | os.PathLike, n_vertices: int | None = None) -> np.ndarray:
    """Read a ``.npy`` of per-vertex probabilities (never unpickles).

    The header is checked against the file's size before any data is read,
    so a damaged header cannot make it allocate more than the file holds.

    Returns
    -------
    (n,) float32 in [0, 1]

    Raises
    ------
    InputError
        Not a ``.npy`` array, truncated, pickled objects, wrong length or
        dtype, NaN/Inf or values outside [0, 1].
    """
    from .mesh import check_input_file

    path = check_input_file(path, extensions=(".npy",), what="probabilities")
    try:
        with open(path, "rb") as f:
            p = _read_npy(f, path)
    except OSError as exc:
        raise InputError(f"{path}: cannot read file ({exc.strerror or type(exc).__name__})") from None
    return validate_probabilities(p, n_vertices, source=str(path))


def _read_npy(f, path: Path) -> np.ndarray:
    from numpy.lib import format as npy

    head = f.read(6)
    f.seek(0)
    if head[:2] == b"PK":
        raise InputError(f"{path}: is an .npz archive, expected one .npy array (one value per vertex)")
    if head != b"\x93NUMPY":
        raise InputError(f"{path}: not a .npy file (no NumPy header)")
    try:
        version = npy.read_magic(f)
        if version not in ((1, 0), (2, 0), (3, 0)):
            raise ValueError(f"unsupported .npy version {version}")
        reader = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
        shape, fortran, dtype = reader(f)
    except Exception as exc:  # numpy's header parser raises ValueError, SyntaxError, tokenize.TokenError, ...
        raise InputError(f"{path}: damaged .npy header ({_first_line(exc)})") from None
    if dtype.hasobject:
        raise InputError(f"{path}: holds Python objects, not numbers (pickled data is never loaded)")
    if dtype.kind not in NUMERIC_KINDS or dtype.itemsize == 0:
        raise InputError(f"{path}: expected numbers, got dtype {dtype}")
    if any(n < 0 for n in shape):
        raise InputError(f"{path}: damaged .npy header (negative shape {shape})")
    count = int(np.prod(shape, dtype=object)) if shape else 1
    expected = count * dtype.itemsize
    available = os.fstat(f.fileno()).st_size - f.tell()
    if expected > available:
        raise InputError(f"{path}: truncated .npy file (header promises {expected} bytes of data, "
                         f"{available} present)")
    try:
        data = np.frombuffer(f.read(expected), dtype=dtype, count=count)
        return data.reshape(shape, order="F" if fortran else "C")
    except (ValueError, TypeError) as exc:
        raise InputError(f"{path}: not a readable .npy array ({_first_line(exc)})") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:200] if text else type(exc).__name__


def save_probabilities(path: str | os.PathLike, p: np.ndarray) -> None:
    """Write ``p`` as float32 ``.npy``, atomically."""
    from .atomic import atomic_path

    with atomic_path(path) as tmp:
        np.save(tmp, np.asarray(p, dtype=np.float32))
