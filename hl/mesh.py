"""Loading and validating triangle meshes: the one validation layer.

Every command and every public function that takes a mesh goes through
:func:`validate_mesh` (and :func:`load_mesh` for files), so a user mistake
is reported in one place, as one :class:`~hl.errors.InputError` line.
Vertex order is the file's order (trimesh ``process=False``): per-vertex
outputs line up with the input file.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError

log = logging.getLogger("hl")

#: File extensions hl reads and writes meshes in (through trimesh).
MESH_EXTENSIONS = (".obj", ".off", ".ply", ".stl", ".glb", ".gltf")


@dataclass
class Mesh:
    """A validated triangle mesh.

    Attributes
    ----------
    V : (n, 3) float64
        Vertex positions, in the input file's order.
    F : (m, 3) int64
        Triangles, indices into ``V``.
    source : Path or None
        The file it came from, if any.
    notes : list of str
        What validation noticed and let through (triangulated polygons,
        duplicate vertices, several components, non-manifold edges).
    """

    V: np.ndarray
    F: np.ndarray
    source: Path | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def n_vertices(self) -> int:
        return len(self.V)

    @property
    def n_faces(self) -> int:
        return len(self.F)

    def to_trimesh(self):
        """The mesh as a ``trimesh.Trimesh`` (no processing, same order)."""
        import trimesh

        return trimesh.Trimesh(self.V, self.F, process=False)


def check_input_file(path: str | os.PathLike, extensions=MESH_EXTENSIONS, what="mesh") -> Path:
    """Raise :class:`InputError` unless ``path`` is an existing file with a known extension."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a {what} file")
    if extensions and path.suffix.lower() not in extensions:
        raise InputError(
            f"{path}: unsupported {what} format '{path.suffix or '(none)'}' "
            f"(expected one of {', '.join(extensions)})")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: file is empty")
    return path


def _count_polygons(path: Path) -> int:
    """Number of faces with more than three corners in a text OBJ/OFF file."""
    suffix = path.suffix.lower()
    if suffix not in (".obj", ".off"):
        return 0
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return 0
    n = 0
    if suffix == ".obj":
        for line in text.splitlines():
            if line.startswith("f ") and len(line.split()) > 4:
                n += 1
    else:
        lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        if not lines:
            return 0
        head = lines[0].split()
        counts = (head[1:] if len(head) > 1 else (lines[1].split() if len(lines) > 1 else []))
        body_start = 1 if len(head) > 1 else 2
        try:
            nv, nf = int(counts[0]), int(counts[1])
        except (ValueError, IndexError):
            return 0
        for line in lines[body_start + nv: body_start + nv + nf]:
            parts = line.split()
            if parts and parts[0].isdigit() and int(parts[0]) > 3:
                n += 1
    return n


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a triangle mesh file, keeping the file's vertex order.

    Parameters
    ----------
    path : str or PathLike
        An OBJ, OFF, PLY, STL, GLB or glTF file.

    Returns
    -------
    Mesh
        Validated; polygons are triangulated (and noted).

    Raises
    ------
    InputError
        Missing, empty, unreadable or corrupt file; no faces; bad indices;
        non-finite coordinates; zero area.

    Examples
    --------
    >>> mesh = hl.load_mesh("cow.obj")                       # doctest: +SKIP
    >>> mesh.V.shape, mesh.F.dtype                           # doctest: +SKIP
    ((2903, 3), dtype('int64'))
    """
    import trimesh

    path = check_input_file(path)
    n_polygons = _count_polygons(path)
    try:
        loaded = trimesh.load(path, process=False, force="mesh")
    except Exception as exc:  # trimesh raises many types on corrupt input
        raise InputError(f"{path}: could not read mesh ({type(exc).__name__}: {exc})".splitlines()[0]) from None
    V = getattr(loaded, "vertices", None)
    F = getattr(loaded, "faces", None)
    if V is None or F is None:
        raise InputError(f"{path}: file holds no triangle mesh")
    mesh = validate_mesh(np.asarray(V), np.asarray(F), source=path)
    if n_polygons:
        mesh.notes.insert(0, f"triangulated {n_polygons} polygon faces")
    for note in mesh.notes:
        log.warning("%s: %s", path, note)
    return mesh


def validate_mesh(V, F, source: str | os.PathLike | None = None) -> Mesh:
    """Check arrays and return a :class:`Mesh` with canonical dtypes.

    Parameters
    ----------
    V : (n, 3) array_like of float
    F : (m, 3) array_like of int
    source : path, optional
        Named in error messages.

    Returns
    -------
    Mesh
        ``V`` float64, ``F`` int64; ``notes`` lists what was let through.
    """
    name = str(source) if source is not None else "mesh"
    try:
        V = np.asarray(V, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: vertex positions are not numbers") from None
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise InputError(f"{name}: expected vertex positions of shape (n, 3), got {V.shape}")
    if F.size == 0:
        raise InputError(f"{name}: mesh has no faces (a point cloud?); hl needs a triangle mesh")
    if F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"{name}: expected triangles of shape (m, 3), got {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        if not np.all(np.isfinite(F)) or np.any(F != np.round(F)):
            raise InputError(f"{name}: face indices are not integers")
    F = F.astype(np.int64)
    if F.min() < 0 or F.max() >= len(V):
        raise InputError(f"{name}: faces index vertices that do not exist "
                         f"(indices {F.min()}..{F.max()}, {len(V)} vertices)")
    if not np.all(np.isfinite(V)):
        bad = int(np.count_nonzero(~np.isfinite(V).all(axis=1)))
        raise InputError(f"{name}: {bad} vertices have NaN or infinite coordinates")
    tri = V[F]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    scale = float(np.ptp(V, axis=0).max())
    if scale == 0 or not np.any(area2 > 1e-12 * scale**2):
        raise InputError(f"{name}: every face is degenerate (zero area)")
    mesh = Mesh(V=V, F=F, source=Path(source) if source is not None else None)
    mesh.notes.extend(_topology_notes(V, F, area2 > 1e-12 * scale**2))
    return mesh


def _topology_notes(V: np.ndarray, F: np.ndarray, nondegenerate: np.ndarray) -> list[str]:
    """Things worth a warning that do not stop the method (it needs no manifold)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    notes = []
    n_degenerate = int(np.count_nonzero(~nondegenerate))
    if n_degenerate:
        notes.append(f"{n_degenerate} degenerate (zero-area) faces")
    _, first, counts = np.unique(np.round(V, 12), axis=0, return_index=True, return_counts=True)
    n_dup = int(np.sum(counts - 1))
    if n_dup:
        notes.append(f"{n_dup} duplicate vertices (kept, vertex order unchanged)")
    edges = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, edge_counts = np.unique(edges, axis=0, return_counts=True)
    n_nonmanifold = int(np.count_nonzero(edge_counts > 2))
    if n_nonmanifold:
        notes.append(f"{n_nonmanifold} non-manifold edges")
    used = np.unique(F)
    n = len(V)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    n_comp, labels = connected_components(graph, directed=False)
    n_comp -= n - len(used)  # unreferenced vertices are their own components
    if n_comp > 1:
        notes.append(f"{n_comp} connected components")
    if len(used) < n:
        notes.append(f"{n - len(used)} vertices used by no face")
    return notes
