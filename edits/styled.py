"""Styled meshes: geometry with colours or a texture, read and written so they line up with the file.

* :class:`~edits.look.Look` — how a surface is coloured, aligned with one
  mesh's vertices and faces: per-vertex colours, per-corner colours (crisp
  boundaries between faces), or a texture with per-corner UVs (so a vertex on
  a UV seam keeps one index). None of them: hl's gray.
* :class:`StyledMesh` — ``V``, ``F`` and a look; what :func:`load_styled`
  returns for a stylized mesh (Text2Mesh's vertex colours and displacements,
  a textured OBJ or GLB, ...).
* :class:`StyledHighlightedMesh` — a :class:`~hl.highlighted_mesh.HighlightedMesh`
  with a look: what ``edits.style`` and ``edits.compose`` return. Later edits
  keep the look (ops that make new vertices carry it at the closest surface
  point) and ``save`` writes it.

Reading keeps the file's vertex order (``hl.mesh.load_mesh``); OBJ UVs are
read per face corner (:mod:`edits.wavefront`), other formats' colours and
textures through trimesh. Writing (:func:`write_styled`):

=========  ==================================  =====================================
format     texture                             colours
=========  ==================================  =====================================
.obj       OUT.mtl + OUT.png, ``f v/vt``        ``v x y z r g b``
.glb       baseColorTexture (seams split)      COLOR_0
.ply       sampled into vertex colours         vertex colours (+ ``highlight`` = p)
.off .stl  none (geometry only, said so)       none
=========  ==================================  =====================================

Formats with one colour or UV per vertex get one vertex per distinct
(vertex, UV) or (vertex, colour) pair; the input's vertices keep their
indices and the copies follow them, and the ``.probabilities.npy`` sidecar
follows the file.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hl.errors import InputError
from hl.highlighted_mesh import GRAY, PLY_PROPERTY, HighlightedMesh, highlight_colors, save_sidecars

from .look import Look
from .texture import split_vertices

log = logging.getLogger("edits")


@dataclass
class StyledMesh:
    """A mesh with colours or a texture.

    Attributes
    ----------
    V : (n, 3) float64
        In the file's vertex order.
    F : (m, 3) int64
    look : Look
    source : Path or None
        The file it was read from, for messages.
    """

    V: np.ndarray
    F: np.ndarray
    look: Look | None = None
    source: Path | None = None

    def __post_init__(self):
        from hl.mesh import validate_mesh

        mesh = validate_mesh(self.V, self.F, source=self.source)
        self.V, self.F = mesh.V, mesh.F
        self.look = (self.look or Look()).checked(len(self.V), len(self.F), str(self.source or "styled mesh"))

    @property
    def name(self) -> str:
        return str(self.source) if self.source is not None else "the styled mesh"

    def save(self, path: str | os.PathLike) -> list[Path]:
        """Write the mesh with its look (format from the extension; see the module docstring)."""
        return write_styled(path, self.V, self.F, self.look)[0]


@dataclass
class StyledHighlightedMesh(HighlightedMesh):
    """A :class:`~hl.highlighted_mesh.HighlightedMesh` whose surface has a :class:`Look`.

    ``replace`` keeps the look when the faces stay the same (moved vertices
    take their colours and UVs along); when an edit makes another meshing,
    the look is carried to the new vertices at the closest point of the old
    surface (a texture is sampled into vertex colours there) and that is
    logged. ``save`` writes the look (see the module docstring) and the
    sidecars, aligned with the file as it reloads.
    """

    look: Look | None = None

    def __post_init__(self):
        super().__post_init__()
        self.look = (self.look or Look()).checked(len(self.V), len(self.F))

    def replace(self, V=None, F=None, p=None, field="keep") -> "StyledHighlightedMesh":
        # validated once, gray; the look follows once V and F are known valid
        new = StyledHighlightedMesh(self.V if V is None else V, self.F if F is None else F,
                                    self.p if p is None else p, self.field if field == "keep" else field)
        look = self.look
        if len(new.V) != len(self.V) or not np.array_equal(new.F, self.F):
            look = carried_look(self.V, self.F, self.look, new.V)
        new.look = look.checked(len(new.V), len(new.F))
        return new

    def save(self, path: str | os.PathLike) -> list[Path]:
        """Write the mesh with its look, ``.probabilities.npy`` and ``.field/`` (when there is one)."""
        written, vertex = write_styled(path, self.V, self.F, self.look, {PLY_PROPERTY: self.p})
        return written + save_sidecars(path, self.p[vertex], self.field)


def carried_look(V: np.ndarray, F: np.ndarray, look: Look, points: np.ndarray) -> Look:
    """The look of surface ``(V, F)`` at ``points`` (k, 3), as vertex colours (closest surface point)."""
    from .carry import closest_points

    if look.kind == "gray":
        return Look()
    _, fid, bary = closest_points(V, F, points)
    log.info("%s carried to %d vertices at the closest point of the surface before the edit%s",
             look.describe().capitalize(), len(points),
             " (sampled into vertex colours)" if look.kind == "texture" else "")
    return Look(vertex_colors=np.clip(look.colors_at(F, fid, bary), 0.0, 1.0))


# ------------------------------------------------------------------ reading

def load_styled(path: str | os.PathLike) -> StyledMesh:
    """Read a styled mesh: geometry in the file's vertex order, and its colours or texture.

    Parameters
    ----------
    path : OBJ (+ MTL + image), GLB / glTF, PLY, OFF or STL

    Raises
    ------
    InputError
        An unreadable mesh, material library or texture (see
        :mod:`edits.wavefront` for what an OBJ may hold).
    """
    from hl.mesh import load_mesh

    mesh = load_mesh(path)
    return StyledMesh(mesh.V, mesh.F, read_look(path, mesh.V, mesh.F), Path(path))


def read_look(path: str | os.PathLike, V: np.ndarray, F: np.ndarray) -> Look:
    """The look stored in mesh file ``path``, whose geometry ``(V, F)`` was already read."""
    path = Path(path)
    if path.suffix.lower() == ".obj":
        from .wavefront import read_obj_look

        look = read_obj_look(path, F, len(V))
    else:
        look = _trimesh_look(path, V, F)
    return look.checked(len(V), len(F), str(path))


def _trimesh_look(path: Path, V: np.ndarray, F: np.ndarray) -> Look:
    import trimesh

    loaded = trimesh.load(path, process=False, force="mesh")
    if len(loaded.vertices) != len(V) or not np.array_equal(np.asarray(loaded.faces), F):
        raise RuntimeError(f"{path}: trimesh's vertices or faces differ from hl.mesh.load_mesh's")
    visual = loaded.visual
    if visual.kind == "texture":
        material = visual.material
        image = getattr(material, "baseColorTexture", None) or getattr(material, "image", None)
        if image is not None and visual.uv is not None and len(visual.uv) == len(V):
            texture = np.asarray(image.convert("RGB"), dtype=np.uint8).copy()
            return Look(texture=texture, uv=np.asarray(visual.uv, np.float64), uv_faces=F.copy())
        if visual.uv is not None and len(visual.uv) == len(V):
            return Look(uv=np.asarray(visual.uv, np.float64), uv_faces=F.copy())
        return Look()
    if visual.kind == "vertex":
        return Look(vertex_colors=np.asarray(visual.vertex_colors)[:, :3] / 255.0)
    if visual.kind == "face":
        rgb = np.asarray(visual.face_colors)[:, :3] / 255.0
        return Look(corner_colors=np.repeat(rgb[:, None, :], 3, axis=1))
    return Look()


def with_input_look(hm: HighlightedMesh, path: str | os.PathLike | None) -> StyledHighlightedMesh:
    """``hm`` with the colours or texture of the file it was read from (``path``), for style/compose.

    A problem with the file's colours (a missing material library or
    texture) is a warning here, and the input is taken as gray. A PLY whose
    colours are exactly hl's highlight colours of ``hm.p`` (an hl output)
    counts as uncoloured: those colours show the region, not the object.
    """
    if isinstance(hm, StyledHighlightedMesh):
        return hm
    look = Look()
    if path is None:
        log.info("the input has no colours of its own here (a run directory's mesh is coloured by its "
                 "highlight): gray is the base; pass MESH to use its colours")
    else:
        try:
            look = read_look(path, hm.V, hm.F)
        except InputError as exc:
            log.warning("%s; the input's own colours are taken as gray", exc)
        if look.kind == "vertex" and np.array_equal(np.round(look.vertex_colors * 255),
                                                     highlight_colors(hm.p)[:, :3].astype(np.float64)):
            log.info("%s: its colours are hl's highlight colours, not the object's: gray is the base", path)
            look = Look(uv=look.uv, uv_faces=look.uv_faces)
        log.info("base: %s (%s)", look.describe(), Path(path).name)
    return StyledHighlightedMesh(hm.V, hm.F, hm.p, hm.field, look)


# ------------------------------------------------------------------ writing

def write_styled(path: str | os.PathLike, V: np.ndarray, F: np.ndarray, look: Look,
                 vertex_attributes: dict | None = None) -> tuple[list[Path], np.ndarray]:
    """Write a mesh with its look, in the format of ``path``'s extension (module docstring).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    look : Look
    vertex_attributes : dict of name -> (n,) float, optional
        Extra float vertex properties (PLY only), e.g. p as ``highlight``.

    Returns
    -------
    written : list of Path
        The mesh file first, then companions (OBJ: ``.mtl``, ``.png``).
    vertex : (n',) int64
        The input vertex of each vertex in the file (``arange(n)`` unless
        seams or colour boundaries split vertices; copies come last).
    """
    from hl.highlighted_mesh import write_mesh
    from hl.mesh import MESH_EXTENSIONS

    path = Path(path)
    ext = path.suffix.lower()
    if ext not in MESH_EXTENSIONS:
        raise InputError(f"{path}: unsupported output format '{ext or '(none)'}' "
                         f"(use one of {', '.join(MESH_EXTENSIONS)})")
    V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
    keep = np.arange(len(V))
    attributes = vertex_attributes or {}
    if ext in (".stl", ".off"):
        if look.kind != "gray":
            log.info("%s: written without colours (%s output holds none here; write .ply, .obj or .glb "
                     "to keep them)", path.name, ext[1:].upper())
        return [write_mesh(path, V, F)], keep
    if look.texture is not None and ext == ".obj":
        from .wavefront import write_obj

        return write_obj(path, V, F, look), keep
    if look.texture is not None and ext in (".glb", ".gltf"):
        return _write_gltf_texture(path, V, F, look)
    if look.texture is not None:
        log.info("%s: %s holds no texture: %s sampled into vertex colours (write .obj or .glb to keep it)",
                 path.name, ext[1:].upper(), look.describe())
        look = Look(vertex_colors=look.vertex_rgb(F, len(V)))
    if look.kind == "corner":
        keep, F, colors = _split_corner_colors(F, look.corner_colors, len(V))
        look = Look(vertex_colors=colors)
        V = V[keep]
    rgb = look.vertex_rgb(F, len(V))
    if ext == ".obj":
        from .wavefront import write_obj

        return write_obj(path, V, F, Look(vertex_colors=rgb)), keep
    rgba = np.concatenate([np.round(rgb * 255), np.full((len(rgb), 1), 255.0)], axis=1).astype(np.uint8)
    if ext in (".glb", ".gltf"):
        import trimesh

        visual = trimesh.visual.ColorVisuals(vertex_colors=rgba)
        return [_write_gltf(path, trimesh.Trimesh(V, F, process=False, visual=visual))], keep
    attributes = {name: np.asarray(values)[keep] for name, values in attributes.items()}
    return [write_mesh(path, V, F, vertex_colors=rgba, vertex_attributes=attributes)], keep


def _split_corner_colors(F, corner_colors, n_vertices):
    """Vertices split where their corners' colours differ; returns (vertex index, F, (n', 3) colours)."""
    quantised = np.round(corner_colors.reshape(-1, 3) * 255).astype(np.int64)
    ids = quantised @ np.array([65536, 256, 1])
    vertex, key, F_split = split_vertices(F, ids.reshape(-1, 3), n_vertices)
    colors = np.tile(GRAY, (len(vertex), 1))
    used = key >= 0
    colors[used] = np.stack([key[used] // 65536, key[used] // 256 % 256, key[used] % 256], axis=1) / 255.0
    if len(vertex) > n_vertices:
        log.info("%d vertices on colour boundaries written twice (one colour per vertex in the file); "
                 "the first %d are the input's, in order", len(vertex) - n_vertices, n_vertices)
    return vertex, F_split, colors


def _write_gltf_texture(path: Path, V, F, look: Look) -> tuple[list[Path], np.ndarray]:
    """GLB/glTF keeps one UV per vertex: split at seams, then a PBR baseColorTexture (through trimesh)."""
    import trimesh
    from PIL import Image

    n = len(V)
    vertex, key, F_split = split_vertices(F, look.uv_faces, n)
    uv = np.where((key >= 0)[:, None], look.uv[np.maximum(key, 0)], 0.0)
    if len(vertex) > n:
        log.info("%s: glTF holds one UV per vertex: %d vertices on texture seams written twice "
                 "(the first %d are the input's, in order)", path.name, len(vertex) - n, n)
    material = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(look.texture),
                                                   metallicFactor=0.0, roughnessFactor=1.0)
    mesh = trimesh.Trimesh(V[vertex], F_split, process=False,
                           visual=trimesh.visual.TextureVisuals(uv=uv, material=material))
    return [_write_gltf(path, mesh)], vertex


def _write_gltf(path: Path, mesh) -> Path:
    """A trimesh mesh as GLB, or as one self-contained .gltf (buffers and images embedded), atomically."""
    import trimesh

    from hl.atomic import write_bytes_atomic

    if path.suffix.lower() == ".glb":
        data = mesh.export(file_type="glb")
    else:  # trimesh would write side files named gltf_buffer_N.bin, shared by every .gltf in the folder
        data = trimesh.exchange.gltf.export_gltf(trimesh.Scene(mesh), embed_buffers=True)["model.gltf"]
    write_bytes_atomic(path, data)
    return path
