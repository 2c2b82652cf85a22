"""Between Blender objects and hl's files: export a mesh, check a run belongs to it, put results on it.

Every ``apply_*`` function reads and checks all it needs first and only then
changes the object, so a failure (a :class:`~.jobs.UserError`) leaves the
object as it was.

How an object and a run are matched (:func:`check_belongs`): the vertex
count must equal the run's ``n_vertices``, and then either the add-on's
export of the object (:func:`export_bytes`) has the sha256 that the run
recorded for its input mesh (``run.json`` ``mesh_sha256``; for a
segmentation, the hash of the mesh file it names), which holds for every run
the add-on started on this geometry; or, for a run made from a file outside
Blender, the object's vertex positions equal those the run wrote
(``highlight.ply``, ``segmentation.ply``) to 1e-6 of the bounding box and the
triangle counts agree (an OBJ imported with Blender's importer keeps its
vertices in order, but drops loose ones: then the counts differ and the run
is refused).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from array import array
from pathlib import Path

import bpy

from . import meshio
from .jobs import UserError
from .npy import NpyError, read_npy

#: Colour attributes the add-on writes.
HIGHLIGHT_COLORS = "hl:highlight"
STYLE_COLORS = "hl:style"


def group_name(region: str) -> str:
    """Vertex group of a highlighted region: ``hl:<region>``."""
    return f"hl:{region.strip()}"


class MeshData:
    """The arrays of a Blender mesh that hl needs, in Blender's order.

    Attributes
    ----------
    co : array('f'), 3n
    loop_starts, loop_totals : array('i'), m
    loop_vertices : array('i')
    """

    def __init__(self, mesh):
        n, m, k = len(mesh.vertices), len(mesh.polygons), len(mesh.loops)
        self.co = array("f", bytes(12 * n))
        self.loop_starts = array("i", bytes(4 * m))
        self.loop_totals = array("i", bytes(4 * m))
        self.loop_vertices = array("i", bytes(4 * k))
        if n:
            mesh.vertices.foreach_get("co", self.co)
        if m:
            mesh.polygons.foreach_get("loop_start", self.loop_starts)
            mesh.polygons.foreach_get("loop_total", self.loop_totals)
        if k:
            mesh.loops.foreach_get("vertex_index", self.loop_vertices)

    @property
    def n_vertices(self) -> int:
        return len(self.co) // 3

    @property
    def n_triangles(self) -> int:
        return meshio.n_triangles(self.loop_totals)

    def obj_bytes(self) -> bytes:
        return meshio.obj_bytes(self.co, self.loop_starts, self.loop_totals, self.loop_vertices)


def mesh_data(obj) -> MeshData:
    """The object's own mesh (no modifiers), Edit Mode changes included."""
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    return MeshData(obj.data)


def export_bytes(obj) -> bytes:
    """The OBJ file the add-on hands to hl for ``obj`` (see :mod:`.meshio`)."""
    return mesh_data(obj).obj_bytes()


def export_mesh(obj, root: Path) -> tuple[Path, str, MeshData]:
    """Write the object's mesh as ``ROOT/meshes/<sha256[:16]>.obj`` (once per geometry).

    The file stays there: ``hl highlight --resume`` checks that a run's input
    mesh is unchanged, and ``hl refine`` reads it.

    Returns
    -------
    path, sha256 hex digest, the mesh arrays
    """
    data = mesh_data(obj)
    if not len(data.loop_totals):
        raise UserError(f"{obj.name} has no faces; hl needs a mesh with faces")
    blob = data.obj_bytes()
    digest = meshio.sha256(blob)
    path = root / "meshes" / f"{digest[:16]}.obj"
    if not (path.is_file() and _file_sha256(path) == digest):
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + f".tmp{os.getpid()}")
            tmp.write_bytes(blob)
            os.replace(tmp, path)
        except OSError as exc:
            raise UserError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path, digest, data


def _file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def up_axis(obj) -> str:
    """hl's ``--up`` for the object: the local axis that its rotation turns to the world's +Z."""
    rotation = obj.matrix_world.to_3x3().normalized()
    return meshio.up_axis(tuple(rotation[2]))


def _read_json(path: Path, what: str):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: cannot read the {what} ({exc})") from None


def _read_array(path: Path, what: str):
    if not path.is_file():
        raise UserError(f"{path.parent}: no {path.name} ({what})")
    try:
        return read_npy(path)
    except (OSError, NpyError) as exc:
        raise UserError(f"{path}: {exc}") from None


def run_kind(run_dir: Path) -> str:
    """'segmentation', 'stylize', 'highlight' (also a refinement) or 'unfinished' (a checkpoint only)."""
    if (run_dir / "labels.json").is_file() and (run_dir / "labels.npy").is_file():
        return "segmentation"
    if (run_dir / "colors.npy").is_file():
        return "stylize"
    if (run_dir / "probabilities.npy").is_file():
        return "highlight"
    if (run_dir / "run.json").is_file():
        return "unfinished"
    raise UserError(f"{run_dir}: not an hl run folder (no probabilities.npy, labels.npy or colors.npy)")


def check_belongs(obj, run_dir: Path, data: MeshData | None = None) -> None:
    """Raise :class:`UserError` unless the run in ``run_dir`` was made on this object's geometry.

    See the module's docstring for the rule.
    """
    run_dir = Path(run_dir)
    data = data or mesh_data(obj)
    if (run_dir / "labels.json").is_file() and not (run_dir / "run.json").is_file():
        record = _read_json(run_dir / "labels.json", "segmentation record")
        mesh = Path(str(record.get("mesh") or ""))
        digest = _file_sha256(mesh) if record.get("mesh") and mesh.is_file() else None
        positions = run_dir / "segmentation.ply"
    elif (run_dir / "run.json").is_file():
        record = _read_json(run_dir / "run.json", "run record")
        digest = record.get("mesh_sha256")
        positions = run_dir / "highlight.ply"
    else:
        raise UserError(f"{run_dir}: no run.json or labels.json, so nothing tells which mesh it belongs to")
    n, m = record.get("n_vertices"), record.get("n_faces")
    if n != data.n_vertices:
        raise UserError(f"{run_dir.name} belongs to another mesh: it was made on {n} vertices, "
                        f"{obj.name} has {data.n_vertices}")
    if digest and digest == meshio.sha256(data.obj_bytes()):
        return
    if m == data.n_triangles and positions.is_file():
        try:
            theirs = meshio.read_ply_positions(positions)
        except (OSError, meshio.PlyError):
            theirs = None
        if theirs is not None and meshio.same_positions(data.co, theirs):
            return
    raise UserError(f"{run_dir.name} belongs to another mesh: same vertex count as {obj.name}, other geometry "
                    f"(its hash and positions differ)")


@contextlib.contextmanager
def object_mode(obj):
    """Leave Edit Mode for the block (vertex groups and attributes are written in Object Mode)."""
    if obj.mode != "EDIT":
        yield
        return
    view_layer = bpy.context.view_layer
    active = view_layer.objects.active
    view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="OBJECT")
    try:
        yield
    finally:
        bpy.ops.object.mode_set(mode="EDIT")
        view_layer.objects.active = active


def _set_group(obj, name: str, weights) -> None:
    group = obj.vertex_groups.get(name)
    if group is None:
        group = obj.vertex_groups.new(name=name)
    for i, w in enumerate(weights):  # every vertex, so that a weight of 0 reads back as 0
        group.add([i], float(w), "REPLACE")
    obj.vertex_groups.active_index = group.index


def _set_colors(mesh, name: str, rgba_linear) -> None:
    colors = mesh.color_attributes
    attribute = colors.get(name)
    if attribute is not None and (attribute.domain != "POINT" or attribute.data_type != "FLOAT_COLOR"):
        colors.remove(attribute)
        attribute = None
    if attribute is None:
        attribute = colors.new(name, "FLOAT_COLOR", "POINT")
    attribute.data.foreach_set("color", rgba_linear)
    colors.active_color = attribute
    if hasattr(colors, "render_color_index"):
        colors.render_color_index = colors.active_color_index
    mesh.update()


def show(color_type: str) -> None:
    """Let every 3D viewport in Solid mode show ``'VERTEX'`` (the colour attribute) or ``'MATERIAL'`` colours."""
    wm = getattr(bpy.context, "window_manager", None)
    for window in (wm.windows if wm else ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                for space in area.spaces:
                    if space.type == "VIEW_3D":
                        try:
                            space.shading.color_type = color_type
                        except TypeError:  # a Blender that names it otherwise: leave the viewport as it is
                            pass


def read_probabilities(run_dir: Path, n_vertices: int) -> array:
    p, shape = _read_array(run_dir / "probabilities.npy", "per-vertex probabilities")
    if shape != (n_vertices,) or p.typecode not in "fd":
        raise UserError(f"{run_dir}: probabilities.npy holds {shape} values; the object has {n_vertices} vertices")
    return p


def run_region(run_dir: Path, key: str = "region") -> str:
    """The region a highlight run looked for (``key`` of its config.json: a stylization's ``prompt``),
    else the folder's name."""
    path = run_dir / "config.json"
    if path.is_file():
        config = _read_json(path, "run configuration")
        region = config.get(key) if isinstance(config, dict) else None
        if isinstance(region, str) and region.strip():
            return region.strip()
    return run_dir.name


def apply_highlight(obj, run_dir: Path, region: str | None = None) -> str:
    """Put a highlight run on the object: group ``hl:<region>`` with weights p, colours, the run's path.

    Returns
    -------
    str
        The vertex group's name.
    """
    run_dir = Path(run_dir).resolve()
    n = len(obj.data.vertices)
    p = read_probabilities(run_dir, n)
    region = region or run_region(run_dir)
    name = group_name(region)
    colors = meshio.highlight_rgba_linear(p)
    with object_mode(obj):
        _set_group(obj, name, p)
        _set_colors(obj.data, HIGHLIGHT_COLORS, colors)
    obj["hl_run"] = str(run_dir)
    obj["hl_group"] = name
    obj["hl_region"] = region
    if "hl_resumable" in obj and obj["hl_resumable"] == str(run_dir):
        del obj["hl_resumable"]
    show("VERTEX")
    return name


def apply_segmentation(obj, out_dir: Path) -> list[str]:
    """One material slot and one vertex group per part of an ``hl-segment`` output.

    Polygon ``j`` gets the material of its triangles' label (hl splits an
    n-gon into a fan; a fan split between labels goes to the label with the
    most area). The vertex group ``hl:<part>`` holds, with weight 1, every
    vertex of the part's polygons. The object's material slots are replaced.

    Returns
    -------
    list of str
        The part names, in label order.
    """
    out_dir = Path(out_dir).resolve()
    record = _read_json(out_dir / "labels.json", "segmentation record")
    labels, shape = _read_array(out_dir / "labels.npy", "per-face labels")
    data = mesh_data(obj)
    if shape != (data.n_triangles,):
        raise UserError(f"{out_dir.name}: labels.npy holds {shape} labels; {obj.name} makes "
                        f"{data.n_triangles} triangles")
    try:
        names = [record["labels"][str(k)] for k in range(len(record["labels"]))]
        colors = [record["colors"][name] for name in names]
    except (KeyError, TypeError):
        raise UserError(f"{out_dir / 'labels.json'}: damaged segmentation record (labels, colors)") from None
    if any(not 0 <= int(label) < len(names) for label in labels):
        raise UserError(f"{out_dir / 'labels.npy'}: labels outside 0..{len(names) - 1}")
    areas = meshio.fan_areas(data.co, data.loop_starts, data.loop_totals, data.loop_vertices)
    per_polygon = meshio.polygon_labels(list(labels), data.loop_totals, areas)
    members = [set() for _ in names]
    for j, label in enumerate(per_polygon):
        s, t = data.loop_starts[j], data.loop_totals[j]
        members[label].update(data.loop_vertices[s:s + t])
    with object_mode(obj):
        mesh = obj.data
        mesh.materials.clear()
        for name, color in zip(names, colors):
            mesh.materials.append(_part_material(name, color))
        mesh.polygons.foreach_set("material_index", array("i", per_polygon))
        for name, vertices in zip(names, members):
            group = obj.vertex_groups.get(group_name(name))
            if group is not None:
                obj.vertex_groups.remove(group)
            group = obj.vertex_groups.new(name=group_name(name))
            group.add(sorted(vertices), 1.0, "REPLACE")
        mesh.update()
    obj["hl_segmentation"] = str(out_dir)
    show("MATERIAL")
    return names


def _part_material(name: str, color: str):
    """Material ``hl:<part>`` in the segmentation's legend colour (viewport and Principled BSDF)."""
    material = bpy.data.materials.get(group_name(name)) or bpy.data.materials.new(group_name(name))
    rgba = meshio.hex_to_linear(color)
    material.diffuse_color = rgba
    material.use_nodes = True
    bsdf = material.node_tree.nodes.get("Principled BSDF")
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = rgba
    return material


def apply_stylize(obj, run_dir: Path, prompt: str) -> str:
    """An ``hl stylize`` run on the object: colours as ``hl:style`` and the displacement as a shape key.

    The shape key ``hl:<prompt>`` holds ``styled.ply``'s positions (exact);
    without that file, ``displacement.npy`` along Blender's vertex normals.
    Its value is set to 1; the user dials it between 0 and 1.

    Returns
    -------
    str
        The shape key's name.
    """
    run_dir = Path(run_dir).resolve()
    n = len(obj.data.vertices)
    rgb, shape = _read_array(run_dir / "colors.npy", "per-vertex colours")
    if shape != (n, 3):
        raise UserError(f"{run_dir.name}: colors.npy holds {shape} values; {obj.name} has {n} vertices")
    if (run_dir / "styled.ply").is_file():
        try:
            positions = meshio.read_ply_positions(run_dir / "styled.ply")
        except (OSError, meshio.PlyError) as exc:
            raise UserError(str(exc)) from None
        if len(positions) != 3 * n:
            raise UserError(f"{run_dir.name}: styled.ply has {len(positions) // 3} vertices; {obj.name} has {n}")
    else:
        d, dshape = _read_array(run_dir / "displacement.npy", "displacement along the normals")
        if dshape != (n,):
            raise UserError(f"{run_dir.name}: displacement.npy holds {dshape} values; {obj.name} has {n} vertices")
        data = mesh_data(obj)
        normals = array("f", bytes(12 * n))
        obj.data.vertices.foreach_get("normal", normals)
        positions = array("d", (data.co[k] + d[k // 3] * normals[k] for k in range(3 * n)))
    colors = meshio.rgb_to_rgba_linear(rgb)
    name = f"hl:{prompt.strip()}"
    with object_mode(obj):
        _set_colors(obj.data, STYLE_COLORS, colors)
        if obj.data.shape_keys is None:
            obj.shape_key_add(name="Basis", from_mix=False)
        key = obj.data.shape_keys.key_blocks.get(name) or obj.shape_key_add(name=name, from_mix=False)
        key.data.foreach_set("co", array("f", positions))
        key.value = 1.0
        obj.data.update()
    obj["hl_style_run"] = str(run_dir)
    show("VERTEX")
    return name


def select_by_weight(obj, group: str, threshold: float) -> int:
    """Select the vertices whose weight in ``group`` is at least ``threshold`` (Edit or Object Mode).

    Edges and faces are selected when all their vertices are. Returns the number selected.
    """
    vg = obj.vertex_groups.get(group)
    if vg is None:
        raise UserError(f"{obj.name} has no vertex group {group}")
    if obj.mode == "EDIT":
        import bmesh

        bm = bmesh.from_edit_mesh(obj.data)
        layer = bm.verts.layers.deform.active
        if layer is None:
            raise UserError(f"{obj.name} has no vertex weights")
        for elements in (bm.faces, bm.edges, bm.verts):  # deselecting a face would deselect its vertices
            for element in elements:
                element.select = False
        chosen = [v for v in bm.verts if v[layer].get(vg.index, 0.0) >= threshold]
        for v in chosen:
            v.select = True
        for e in bm.edges:
            if e.verts[0].select and e.verts[1].select:
                e.select = True
        for f in bm.faces:
            if all(v.select for v in f.verts):
                f.select = True
        bmesh.update_edit_mesh(obj.data, loop_triangles=False, destructive=False)
        return len(chosen)
    mesh = obj.data
    selected = [False] * len(mesh.vertices)
    for v in mesh.vertices:
        for g in v.groups:
            if g.group == vg.index and g.weight >= threshold:
                selected[v.index] = True
    mesh.vertices.foreach_set("select", selected)
    for e in mesh.edges:
        e.select = all(selected[i] for i in e.vertices)
    for f in mesh.polygons:
        f.select = all(selected[i] for i in f.vertices)
    mesh.update()
    return sum(selected)


def selected_vertices(obj) -> list[int]:
    """Indices of the selected vertices (Edit Mode's selection included)."""
    data_mesh = obj.data
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    flags = [False] * len(data_mesh.vertices)
    data_mesh.vertices.foreach_get("select", flags)
    return [i for i, f in enumerate(flags) if f]
