"""The common currency of every operation: a mesh with per-vertex probabilities.

A :class:`HighlightedMesh` is what ``hl.highlight`` returns (as ``.mesh``),
what every edit takes and gives back, and what segmentation reads per class.
It may carry the :class:`~hl.field.HighlightField` that made ``p``, so that
operations which create vertices can query it instead of interpolating.

On disk the region rides with the mesh file as sidecars, so that any
command can pick it up with ``--from FILE``::

    out.ply                   geometry (PLY also stores p as vertex property "highlight")
    out.probabilities.npy     p, float32, one per vertex in file order
    out.field/                the field (field.safetensors + field.json), when there is one
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, replace as dc_replace
from pathlib import Path

import numpy as np

from .errors import InputError
from .field import HighlightField
from .mesh import MESH_EXTENSIONS, check_input_file, load_mesh, validate_mesh
from .probabilities import load_probabilities, save_probabilities, validate_probabilities

HIGHLIGHT = np.array([204, 255, 0], dtype=np.float64) / 255
GRAY = np.array([180, 180, 180], dtype=np.float64) / 255
#: Name of the float vertex property that holds p in PLY files.
PLY_PROPERTY = "highlight"


def sidecar_paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """``(probabilities.npy, field folder)`` that ride with mesh file ``path``."""
    path = Path(path)
    stem = path.with_suffix("")
    return Path(f"{stem}.probabilities.npy"), Path(f"{stem}.field")


def highlight_colors(p: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """Per-vertex RGBA uint8: highlighter yellow where ``p >= threshold``, gray elsewhere."""
    rgb = np.where((np.asarray(p) >= threshold)[:, None], HIGHLIGHT, GRAY)
    return np.concatenate([np.round(rgb * 255), np.full((len(rgb), 1), 255)], axis=1).astype(np.uint8)


def highlighted_share(V: np.ndarray, F: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """(share of vertices, share of surface area) in ``mask``; a vertex owns a third of each face it is in.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    mask : (n,) bool
    """
    e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    face_area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    vertex_area = np.bincount(F.ravel(), weights=np.repeat(face_area / 3, 3), minlength=len(V))
    total = vertex_area.sum()
    return float(mask.mean()) if len(mask) else 0.0, float(vertex_area[mask].sum() / total) if total > 0 else 0.0


@dataclass
class HighlightedMesh:
    """A triangle mesh with a probability per vertex.

    Attributes
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    p : (n,) float32 in [0, 1]
    field : HighlightField or None
        The field that produced ``p``, in its own frame; None for
        probabilities that came from a file.
    """

    V: np.ndarray
    F: np.ndarray
    p: np.ndarray
    field: HighlightField | None = None

    def __post_init__(self):
        mesh = validate_mesh(self.V, self.F, notes=False)  # checked, not reported: load_mesh reports a file's notes
        self.V, self.F = mesh.V, mesh.F
        self.p = validate_probabilities(self.p, len(self.V))

    @property
    def mask(self) -> np.ndarray:
        """(n,) bool, ``p >= 0.5``."""
        return self.p >= 0.5

    def replace(self, V=None, F=None, p=None, field="keep") -> "HighlightedMesh":
        """A copy with some parts replaced (the field is kept unless given)."""
        return HighlightedMesh(self.V if V is None else V, self.F if F is None else F,
                               self.p if p is None else p, self.field if field == "keep" else field)

    def save(self, path: str | os.PathLike) -> list[Path]:
        """Write the mesh (format from the extension) and its sidecars; return the paths written."""
        return save_highlighted(self, path)

    def show(self, **options) -> None:
        """Display it in a notebook: :func:`hl.show` (3D view and picture; same options)."""
        from .viewer.notebook import show

        show(self, **options)

    @classmethod
    def load(cls, path: str | os.PathLike, probabilities: str | os.PathLike | None = None) -> "HighlightedMesh":
        """Read a mesh and the region riding with it (see module docstring)."""
        return load_highlighted(path, probabilities)


def save_highlighted(hm: HighlightedMesh, path: str | os.PathLike, threshold: float = 0.5) -> list[Path]:
    """Write ``hm`` to ``path`` plus ``.probabilities.npy`` (and ``.field/``).

    PLY output stores p as the float vertex property ``highlight`` and
    colours vertices (highlight where ``p >= threshold``, gray elsewhere);
    other formats carry colours where they can and rely on the sidecar.
    """
    path = Path(path)
    if path.suffix.lower() not in MESH_EXTENSIONS:
        raise InputError(f"{path}: unsupported output format '{path.suffix or '(none)'}' "
                         f"(use one of {', '.join(MESH_EXTENSIONS)})")
    write_mesh(path, hm.V, hm.F, vertex_colors=highlight_colors(hm.p, threshold),
               vertex_attributes={PLY_PROPERTY: hm.p})
    return [path] + save_sidecars(path, hm.p, hm.field)


def save_sidecars(path: str | os.PathLike, p: np.ndarray, field=None) -> list[Path]:
    """Write ``OUT.probabilities.npy`` and, when there is a field, ``OUT.field/`` beside ``path``.

    The field folder is built beside its final place and renamed in; with
    no field, a stale ``OUT.field/`` is removed (it must not ride with new
    probabilities).

    Parameters
    ----------
    path : the mesh file the sidecars go with
    p : (n,) float per vertex of the file as written
    field : HighlightField or None

    Returns
    -------
    list of Path
        The probabilities file, then the field folder when written.
    """
    p_path, field_path = sidecar_paths(path)
    save_probabilities(p_path, p)
    if field is None:
        if field_path.exists():
            shutil.rmtree(field_path)
        return [p_path]
    if field.click_start is not None and len(field.click_start) != len(p):  # of the mesh its clicks were made on
        field = dc_replace(field, click_start=None)
    tmp = field_path.with_name(field_path.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    field.save(tmp)
    shutil.rmtree(field_path, ignore_errors=True)
    os.replace(tmp, field_path)
    return [p_path, field_path]


def write_mesh(path: str | os.PathLike, V: np.ndarray, F: np.ndarray, vertex_colors=None,
               face_colors=None, vertex_attributes: dict | None = None, comments: list | None = None) -> Path:
    """Write a mesh atomically, in the format of ``path``'s extension.

    PLY is written by :func:`ply_bytes` with double-precision coordinates, so
    that an edit leaves the vertices it does not move exactly where they were
    in the input file; the other formats go through trimesh.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    vertex_colors, face_colors : (n, 4) / (m, 4) uint8, optional
    vertex_attributes : dict of name -> (n,) float, optional
        Written as extra float vertex properties (PLY only).
    comments : list of str, optional
        PLY header comments (PLY only), e.g. what made the file.
    """
    import trimesh

    from .atomic import atomic_path, write_bytes_atomic

    path = Path(path)
    if path.suffix.lower() == ".ply":
        write_bytes_atomic(path, ply_bytes(V, F, vertex_colors, face_colors, vertex_attributes, comments))
        return path
    mesh = trimesh.Trimesh(V, F, process=False)
    if face_colors is not None:
        mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=face_colors)
    elif vertex_colors is not None:
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=vertex_colors)
    with atomic_path(path) as tmp:
        mesh.export(tmp, file_type=path.suffix.lower().lstrip("."))
    return path


def ply_bytes(V: np.ndarray, F: np.ndarray, vertex_colors=None, face_colors=None,
              vertex_attributes: dict | None = None, comments: list | None = None) -> bytes:
    """A binary little-endian PLY file of the mesh, with ``property double x/y/z``.

    trimesh's PLY exporter always writes ``float`` (float32) coordinates,
    which moves a vertex by up to about 6e-8 of its coordinate; doubles keep
    every float64 exactly. MeshLab, Blender (its importer reads any PLY
    scalar type and keeps float32 itself) and trimesh read double ``x``
    properties; the rest of the layout is trimesh's (``red green blue
    alpha`` uchar colours, float extra properties, ``list uchar int
    vertex_indices``), so files read back as before.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    vertex_colors, face_colors : (n, 3 or 4) / (m, 3 or 4) uint8, optional
        RGB(A); alpha 255 where not given.
    vertex_attributes : dict of name -> (n,) float, optional
        Extra vertex properties, stored as float32 (e.g. ``highlight`` = p).
    comments : list of str, optional
        ``comment`` lines of the header (one line each, ASCII).

    Returns
    -------
    bytes
    """
    V, F = np.asarray(V, np.float64), np.asarray(F)
    header = ["ply", "format binary_little_endian 1.0"]
    for comment in comments or []:
        if "\n" in comment or "\r" in comment or not comment.isascii():
            raise ValueError("a PLY comment is one line of ASCII")
        header.append(f"comment {comment}")
    header.append(f"element vertex {len(V)}")
    fields = [(axis, "<f8") for axis in "xyz"]
    header += [f"property double {axis}" for axis in "xyz"]
    columns = {axis: V[:, k] for k, axis in enumerate("xyz")}
    if vertex_colors is not None:
        fields, header = _add_rgba(fields, header, columns, vertex_colors)
    for name, values in (vertex_attributes or {}).items():
        fields.append((name, "<f4"))
        header.append(f"property float {name}")
        columns[name] = np.asarray(values, np.float32)
    vertices = np.empty(len(V), dtype=fields)
    for name, values in columns.items():
        vertices[name] = values
    header += [f"element face {len(F)}", "property list uchar int vertex_indices"]
    face_fields, face_columns = [("count", "u1"), ("index", "<i4", (3,))], {"count": 3, "index": F}
    if face_colors is not None:
        face_fields, header = _add_rgba(face_fields, header, face_columns, face_colors)
    faces = np.empty(len(F), dtype=face_fields)
    for name, values in face_columns.items():
        faces[name] = values
    header.append("end_header")
    return ("\n".join(header) + "\n").encode("ascii") + vertices.tobytes() + faces.tobytes()


def _add_rgba(fields: list, header: list, columns: dict, colors) -> tuple[list, list]:
    """PLY ``red green blue alpha`` uchar properties for (k, 3 or 4) uint8 ``colors``."""
    colors = np.asarray(colors, np.uint8)
    for k, channel in enumerate(("red", "green", "blue", "alpha")):
        fields.append((channel, "u1"))
        header.append(f"property uchar {channel}")
        columns[channel] = colors[:, k] if k < colors.shape[1] else 255
    return fields, header


def load_highlighted(path: str | os.PathLike, probabilities: str | os.PathLike | None = None) -> HighlightedMesh:
    """Read a mesh and its region: explicit ``probabilities`` file, else the
    ``.probabilities.npy`` sidecar, else the PLY ``highlight`` property;
    the ``.field/`` sidecar when present."""
    path = check_input_file(path)
    mesh = load_mesh(path)
    p_path, field_path = sidecar_paths(path)
    if probabilities is not None:
        p = load_probabilities(probabilities, mesh.n_vertices)
    elif p_path.is_file():
        p = load_probabilities(p_path, mesh.n_vertices)
    else:
        p = _ply_highlight_property(path, mesh.n_vertices)
        if p is None:
            raise InputError(f"{path}: no region rides with this mesh (expected {p_path.name} beside it, "
                             f"or a PLY '{PLY_PROPERTY}' vertex property)")
    field = HighlightField.load(field_path) if field_path.is_dir() and probabilities is None else None
    return HighlightedMesh(mesh.V, mesh.F, p, field)


def _ply_highlight_property(path: Path, n_vertices: int):
    if path.suffix.lower() != ".ply":
        return None
    import trimesh

    try:
        loaded = trimesh.load(path, process=False, force="mesh")
        values = loaded.metadata.get("_ply_raw", {}).get("vertex", {}).get("data", None)
        if values is not None and PLY_PROPERTY in values.dtype.names:
            return validate_probabilities(values[PLY_PROPERTY], n_vertices, source=f"{path} ({PLY_PROPERTY})")
    except InputError:
        raise
    except Exception:
        return None
    return None
