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
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError

log = logging.getLogger("hl")

#: File extensions hl reads and writes meshes in (through trimesh).
MESH_EXTENSIONS = (".obj", ".off", ".ply", ".stl", ".glb", ".gltf")
#: Larger coordinates overflow the area and normal computations (squares of 1e154 overflow float64).
MAX_COORDINATE = 1e100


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
    """Number of faces with more than three corners in a text OFF file."""
    if path.suffix.lower() != ".off":
        return 0
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return 0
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
    n = 0
    for line in lines[body_start + nv: body_start + nv + nf]:
        parts = line.split()
        if parts and parts[0].isdigit() and int(parts[0]) > 3:
            n += 1
    return n


def _ply_polygons(loaded) -> int:
    """Number of faces with more than three corners that trimesh's PLY reader triangulated."""
    try:
        faces = loaded.metadata["_ply_raw"]["face"]["data"]
        indices = faces["vertex_indices"] if not isinstance(faces, dict) else faces["vertex_indices"]
    except (AttributeError, KeyError, TypeError, ValueError, IndexError):
        return 0
    if getattr(indices, "dtype", None) == object:
        return int(sum(len(f) > 3 for f in indices))
    return 0


def _obj_index(token: str, n_vertices: int, path: Path, number: int) -> int:
    """0-based vertex index of one ``f`` corner (``i``, ``i/t``, ``i//n``, ``i/t/n``; negative = relative)."""
    head = token.split("/", 1)[0]
    try:
        index = int(head)
    except ValueError:
        raise InputError(f"{path}: line {number}: face corner '{token[:40]}' is not a vertex index") from None
    if index > 0:
        return index - 1
    if index < 0 and n_vertices + index >= 0:
        return n_vertices + index
    raise InputError(f"{path}: line {number}: face corner '{token[:40]}' indexes a vertex that does not exist "
                     f"({n_vertices} vertices defined before this line)")


_PLAIN_FLOATS = re.compile(r"[-+0-9.eE ]*")
_PLAIN_INTS = re.compile(r"[0-9 ]*")
_CORNER_EXTRAS = re.compile(r"/[^ ]*")


def _read_obj_fast(text: str):
    """Vectorised reading of the common case (three plain numbers per ``v``, triangles with
    positive indices); None when anything is unusual, so that the line-by-line reader
    handles it and reports errors with line numbers."""
    import warnings

    lines = text.splitlines()
    v_lines = [ln for ln in lines if ln.startswith("v ")]
    f_lines = [ln for ln in lines if ln.startswith("f ")]
    if not v_lines or not f_lines or any(ln.startswith(("v\t", "f\t")) for ln in lines):
        return None
    if any(len(ln.split()) != 4 for ln in v_lines) or any(ln.count(" ") != 3 for ln in f_lines):
        return None
    v_text = " ".join(ln[2:] for ln in v_lines)
    f_text = _CORNER_EXTRAS.sub("", " ".join(ln[2:] for ln in f_lines))
    if not _PLAIN_FLOATS.fullmatch(v_text) or not _PLAIN_INTS.fullmatch(f_text):
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            V = np.fromstring(v_text, dtype=np.float64, sep=" ")
            F = np.fromstring(f_text, dtype=np.int64, sep=" ")
        except ValueError:
            return None
    if len(V) != 3 * len(v_lines) or len(F) != 3 * len(f_lines):
        return None
    F = F.reshape(-1, 3) - 1
    if F.min() < 0 or F.max() >= len(v_lines):
        return None
    return V.reshape(-1, 3), F, 0


def read_obj(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, int]:
    """Read the geometry of a Wavefront OBJ exactly as the file orders it.

    Unlike trimesh's reader this keeps every ``v`` line as one vertex in
    file order (trimesh splits vertices at texture seams and drops unused
    ones, so per-vertex outputs would no longer line up with the file).
    Texture coordinates, normals, groups and materials are ignored;
    polygons are split into triangle fans.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    n_polygons : int
        Faces with more than three corners (triangulated).

    Raises
    ------
    InputError
        Binary or unparsable content, faces that index missing vertices.
    """
    path = Path(path)
    data = path.read_bytes()
    if b"\0" in data:
        raise InputError(f"{path}: not a text OBJ file (it contains binary data)")
    text = data.decode("utf-8", errors="replace").replace("\\\r\n", " ").replace("\\\n", " ")
    fast = _read_obj_fast(text)
    return fast if fast is not None else _read_obj_lines(text, path)


def _read_obj_lines(text: str, path: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """The line-by-line OBJ reader: any valid OBJ, and errors that name the line."""
    vertices: list[list[float]] = []
    faces: list[tuple[int, int, int]] = []
    face_lines: list[int] = []  # line number of each triangle, to name the line of a bad index
    n_polygons = 0
    for number, line in enumerate(text.splitlines(), 1):
        if not line.startswith(("v ", "v\t", "f ", "f\t")):
            continue  # vt, vn, o, g, usemtl, s, l, p, comments: not geometry we use
        parts = line.split("#", 1)[0].split()
        if parts[0] == "v":
            try:
                xyz = [float(x) for x in parts[1:4]]
            except ValueError:
                xyz = []
            if len(xyz) != 3:
                raise InputError(f"{path}: line {number}: a vertex needs three numbers, got "
                                 f"'{line.strip()[:60]}' (truncated or corrupt file?)")
            vertices.append(xyz)
        else:
            corners = [_obj_index(t, len(vertices), path, number) for t in parts[1:]]
            if len(corners) < 3:
                raise InputError(f"{path}: line {number}: a face needs at least three corners, "
                                 f"got '{line.strip()[:60]}' (truncated or corrupt file?)")
            if len(corners) > 3:
                n_polygons += 1
            faces.extend((corners[0], corners[k], corners[k + 1]) for k in range(1, len(corners) - 1))
            face_lines.extend([number] * (len(corners) - 2))
    V = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(F) and F.max() >= len(V):  # absolute indices may point forward, so check at the end
        bad = int(np.flatnonzero((F >= len(V)).any(axis=1))[0])
        raise InputError(f"{path}: line {face_lines[bad]}: face indexes vertex {int(F[bad].max()) + 1}, "
                         f"which does not exist (the file has {len(V)} vertices)")
    return V, F, n_polygons


def load_mesh(path: str | os.PathLike, report: bool = True) -> Mesh:
    """Read a triangle mesh file, keeping the file's vertex order.

    Parameters
    ----------
    path : str or PathLike
        An OBJ, OFF, PLY, STL, GLB or glTF file.
    report : bool
        Log each of the mesh's ``notes`` as a warning (False: a caller that has reported the same
        geometry's notes already).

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
    path = check_input_file(path)
    _check_format(path)
    try:
        if path.suffix.lower() == ".obj":
            V, F, n_polygons = read_obj(path)
        else:
            V, F, n_polygons = _load_with_trimesh(path)
    except InputError:
        raise
    except OSError as exc:
        raise InputError(f"{path}: cannot read file ({exc.strerror or type(exc).__name__})") from None
    except Exception as exc:  # trimesh raises many types on corrupt input
        first = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else ""
        raise InputError(f"{path}: could not read mesh, the file is corrupt or truncated "
                         f"({type(exc).__name__}{': ' + first if first else ''})") from None
    if len(F) == 0:
        what = f"{len(V)} vertices but no faces (a point cloud?)" if len(V) else "no vertices and no faces"
        raise InputError(f"{path}: file holds {what}; hl needs a triangle mesh")
    mesh = validate_mesh(V, F, source=path)
    if n_polygons:
        mesh.notes.insert(0, f"triangulated {counted(n_polygons, 'polygon face')} (now {mesh.n_faces} triangles)")
    if report:
        for note in mesh.notes:
            log.warning("%s: %s", path, note)
    return mesh


def _sniff(head: bytes) -> str | None:
    """The mesh format the first bytes of a file look like (PLY, GLB, OFF, OBJ), or None."""
    if head.startswith(b"ply"):
        return "PLY"
    if head.startswith(b"glTF"):
        return "GLB"
    if b"\0" in head:
        return None
    lines = [ln.strip() for ln in head.decode("utf-8", errors="replace").splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if lines and lines[0].split()[0].endswith("OFF"):
        return "OFF"
    if any(ln.startswith(("v ", "f ")) for ln in lines):
        return "OBJ"
    return None


def _check_format(path: Path) -> None:
    """Refuse a file whose content is plainly not the format its extension says (a renamed file)."""
    with open(path, "rb") as f:
        head = f.read(4096)
    expected = {".ply": "PLY", ".glb": "GLB", ".off": "OFF", ".obj": "OBJ"}.get(path.suffix.lower())
    found = _sniff(head)
    if expected is None or found == expected or (expected == "OBJ" and found is None and b"\0" not in head):
        return
    looks = f"; it looks like a{'n' if found in ('OBJ', 'OFF') else ''} {found} file: wrong extension?" if found else ""
    what = {"PLY": "no 'ply' header", "GLB": "no 'glTF' header", "OFF": "no 'OFF' header",
            "OBJ": "binary content"}[expected]
    raise InputError(f"{path}: not a{'n' if expected in ('OBJ', 'OFF') else ''} {expected} file ({what}{looks})")


def _load_with_trimesh(path: Path) -> tuple[np.ndarray, np.ndarray, int]:
    import trimesh

    n_polygons = _count_polygons(path)
    loaded = trimesh.load(path, process=False, force="mesh")
    V = getattr(loaded, "vertices", None)
    F = getattr(loaded, "faces", None)
    if V is None:
        raise InputError(f"{path}: file holds no triangle mesh")
    if F is None:
        F = np.zeros((0, 3), np.int64)
    if path.suffix.lower() == ".ply":
        n_polygons = _ply_polygons(loaded)
    V, F = np.asarray(V), np.asarray(F)
    if len(F) == 0 and len(V) == 0:  # force="mesh" drops the points of a point cloud: count them
        points = getattr(trimesh.load(path, process=False), "vertices", None)
        if points is not None and len(points):
            V = np.asarray(points)
    return V, F, n_polygons


def validate_mesh(V, F, source: str | os.PathLike | None = None, notes: bool = True) -> Mesh:
    """Check arrays and return a :class:`Mesh` with canonical dtypes.

    Parameters
    ----------
    V : (n, 3) array_like of float
    F : (m, 3) array_like of int
    source : path, optional
        Named in error messages.
    notes : bool
        Look for what validation lets through (duplicate vertices, several components, ...: most of
        the cost on a big mesh). False leaves ``notes`` empty, for arrays whose notes nobody reads
        (those of a mesh already loaded and reported).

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
    try:
        F = np.asarray(F)
    except (TypeError, ValueError):
        raise InputError(f"{name}: face indices are not an array of integers") from None
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise InputError(f"{name}: expected vertex positions of shape (n, 3), got {V.shape}")
    if F.size == 0:
        raise InputError(f"{name}: mesh has no faces (a point cloud?); hl needs a triangle mesh")
    if F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"{name}: expected triangles of shape (m, 3), got {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        if not (np.issubdtype(F.dtype, np.floating) or F.dtype == np.bool_):
            raise InputError(f"{name}: face indices are not integers (dtype {F.dtype})")
        if not np.all(np.isfinite(F)) or np.any(F != np.round(F)) or np.abs(F).max() >= 2**62:
            raise InputError(f"{name}: face indices are not integers")
    elif F.dtype == np.uint64 and F.max() >= 2**63:
        raise InputError(f"{name}: faces index vertices that do not exist (index {F.max()}, {len(V)} vertices)")
    F = F.astype(np.int64)
    if F.min() < 0 or F.max() >= len(V):
        raise InputError(f"{name}: faces index vertices that do not exist "
                         f"(indices {F.min()}..{F.max()}, {len(V)} vertices)")
    if not np.all(np.isfinite(V)):
        bad = int(np.count_nonzero(~np.isfinite(V).all(axis=1)))
        raise InputError(f"{name}: {bad} vertices have NaN or infinite coordinates")
    if np.abs(V).max() > MAX_COORDINATE:
        raise InputError(f"{name}: coordinates up to {np.abs(V).max():.3g} are too large to work with "
                         f"(limit {MAX_COORDINATE:.0e}); rescale the mesh")
    tri = V[F]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    scale = float(np.ptp(V, axis=0).max())
    if scale == 0 or not np.any(area2 > 1e-12 * scale**2):
        raise InputError(f"{name}: every face is degenerate (zero area)")
    mesh = Mesh(V=V, F=F, source=Path(source) if source is not None else None)
    if notes:
        mesh.notes.extend(_topology_notes(V, F, area2 > 1e-12 * scale**2))
    return mesh


def counted(n: int, one: str, many: str | None = None) -> str:
    """'1 vertex', '2 vertices': a count with its noun in the right number (``many`` defaults to ``one`` + s)."""
    return f"{n} {one if n == 1 else many or one + 's'}"


def _topology_notes(V: np.ndarray, F: np.ndarray, nondegenerate: np.ndarray) -> list[str]:
    """Things worth a warning that do not stop the method (it needs no manifold)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    notes = []
    n_degenerate = int(np.count_nonzero(~nondegenerate))
    if n_degenerate:
        notes.append(counted(n_degenerate, "degenerate (zero-area) face"))
    _, first, counts = np.unique(np.round(V, 12), axis=0, return_index=True, return_counts=True)
    n_dup = int(np.sum(counts - 1))
    if n_dup:
        notes.append(counted(n_dup, "duplicate vertex", "duplicate vertices") + " (kept, vertex order unchanged)")
    edges = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, edge_counts = np.unique(edges[:, 0] * len(V) + edges[:, 1], return_counts=True)  # 1-D keys: 30x faster
    n_nonmanifold = int(np.count_nonzero(edge_counts > 2))
    if n_nonmanifold:
        notes.append(counted(n_nonmanifold, "non-manifold edge"))
    used = np.unique(F)
    n = len(V)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    n_comp, labels = connected_components(graph, directed=False)
    n_comp -= n - len(used)  # unreferenced vertices are their own components
    if n_comp > 1:
        notes.append(f"{n_comp} connected components")
    if len(used) < n:
        notes.append(counted(n - len(used), "vertex", "vertices") + " used by no face")
    return notes
