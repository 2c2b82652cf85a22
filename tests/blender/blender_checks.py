"""Runs INSIDE headless Blender: installs the add-on zip, runs every check, writes what it saw as JSON.

    blender -b --factory-startup --python blender_checks.py -- FACTS.json ADDON.zip RUNS_DIR [--stylize]

The pytest side (test_blender_addon.py) compares these facts with hl's own
files (probabilities.npy, labels.npy, ...), so that nothing here decides
what is right. A check that raises records its traceback instead of facts.
"""

import json
import math
import sys
import traceback

import bmesh
import bpy

ARGS = sys.argv[sys.argv.index("--") + 1:]
FACTS, ZIP, RUNS = ARGS[:3]
STYLIZE = "--stylize" in ARGS
TINY = "--clip hl-tiny:random --iterations 3 --bank-size 8 --primary-view 0,0 --device cpu"
facts = {}


def check(fn):
    try:
        facts[fn.__name__] = fn()
    except Exception:
        facts[fn.__name__] = {"crash": traceback.format_exc()}
    return fn


def object_mode():
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")


def activate(obj):
    object_mode()
    for other in bpy.context.view_layer.objects:
        other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


def weights(obj, name):
    """Weight of each vertex in the group ``name``; None where a vertex is not in it."""
    index = obj.vertex_groups[name].index
    return [next((g.weight for g in v.groups if g.group == index), None) for v in obj.data.vertices]


def coordinates(obj):
    return [c for v in obj.data.vertices for c in v.co]


def snapshot(obj):
    """Everything the add-on could change on an object."""
    object_mode()
    if obj.type != "MESH":
        return {"props": {k: str(obj[k]) for k in obj.keys()}}
    mesh = obj.data
    return {"groups": {g.name: weights(obj, g.name) for g in obj.vertex_groups},
            "attributes": sorted(a.name for a in mesh.attributes if not a.name.startswith(".")),
            "props": {k: str(obj[k]) for k in obj.keys()},
            "materials": [m.name if m else None for m in mesh.materials],
            "shape_keys": [k.name for k in mesh.shape_keys.key_blocks] if mesh.shape_keys else [],
            "co": coordinates(obj), "mode": obj.mode}


def report_of(call):
    """The one-line report of an operator that fails (bpy.ops raises it as RuntimeError)."""
    try:
        call()
    except RuntimeError as exc:
        return str(exc)
    return None


def uv_split_vertices(mesh):
    """Vertices with more than one UV coordinate (on a UV seam)."""
    uv = mesh.uv_layers.active.data
    seen = {}
    for loop in mesh.loops:
        seen.setdefault(loop.vertex_index, set()).add(tuple(round(c, 6) for c in uv[loop.index].uv))
    return sum(len(s) > 1 for s in seen.values())

def make_can():
    """A cylinder with n-gon caps and UV seams, its vertices shuffled, three loose vertices, turned Y-up."""
    bpy.ops.mesh.primitive_cylinder_add(vertices=12, radius=1.0, depth=2.5, end_fill_type="NGON",
                                        calc_uvs=True, location=(0, 0, 0))
    can = bpy.context.active_object
    can.name = "Can"
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.subdivide(number_cuts=1)  # quads on the side, n-gons stay n-gons
    bpy.ops.mesh.sort_elements(type="RANDOMIZE", elements={"VERT"}, seed=7)
    bpy.ops.mesh.sort_elements(type="RANDOMIZE", elements={"FACE"}, seed=8)
    bpy.ops.object.mode_set(mode="OBJECT")
    bm = bmesh.new()
    bm.from_mesh(can.data)
    for xyz in ((0.2, 0.1, 0.3), (-0.4, 0.2, -0.5), (0.0, 0.9, 1.0)):
        bm.verts.new(xyz)
    bm.to_mesh(can.data)
    bm.free()
    can.rotation_euler = (math.pi / 2, 0, 0)  # local +Y now points up: hl gets --up y
    return can


def install():
    bpy.ops.preferences.addon_install(filepath=ZIP)
    bpy.ops.preferences.addon_enable(module="hl_blender")
    prefs = bpy.context.preferences.addons["hl_blender"].preferences
    prefs.runs_folder = RUNS
    return prefs


prefs = install()
cube = bpy.data.objects["Cube"]
can = make_can()


@check
def highlight():
    activate(can)
    bpy.ops.hl.highlight(region="lid", object="can", options=TINY, wait=True)
    mesh = can.data
    colors = mesh.color_attributes["hl:highlight"]
    return {"run": can["hl_run"], "group": can["hl_group"], "weights": weights(can, "hl:lid"),
            "co": coordinates(can), "colors": [c for d in colors.data for c in d.color],
            "color_domain": colors.domain, "active_color": mesh.color_attributes.active_color.name,
            "loop_totals": [p.loop_total for p in mesh.polygons], "n_vertices": len(mesh.vertices),
            "uv_split_vertices": uv_split_vertices(mesh)}



@check
def threshold():
    p = sorted(facts["highlight"]["weights"])
    high, low = p[len(p) // 2], p[len(p) // 4]  # a random CLIP's p are anywhere: take thresholds inside them
    activate(can)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.hl.select(threshold=high)
    object_mode()
    operator = [v.select for v in can.data.vertices]
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.context.scene.hl.threshold = low  # the slider re-selects in Edit Mode
    object_mode()
    slider = [v.select for v in can.data.vertices]
    return {"operator": operator, "operator_t": high, "slider": slider, "slider_t": low}


def bare_copy(obj, name):
    """The same mesh as ``obj`` with none of the add-on's results on it."""
    copy = obj.copy()
    copy.data = obj.data.copy()
    copy.name = name
    for key in list(copy.keys()):
        del copy[key]
    copy.vertex_groups.clear()
    for attribute in list(copy.data.color_attributes):
        copy.data.color_attributes.remove(attribute)
    bpy.context.collection.objects.link(copy)
    return copy


@check
def open_run():
    run = facts["highlight"]["run"]
    twin = bare_copy(can, "Twin")
    activate(twin)
    bpy.ops.hl.open_run(directory=run)
    moved = bare_copy(can, "Moved")
    moved.data.vertices[0].co.x += 0.05
    out = {"twin_weights": weights(twin, "hl:lid"), "twin_run": twin["hl_run"], "mismatches": {}}
    for obj in (cube, moved):
        activate(obj)
        before = snapshot(obj)
        message = report_of(lambda: bpy.ops.hl.open_run(directory=run))
        out["mismatches"][obj.name] = {"message": message, "before": before, "after": snapshot(obj)}
    return out


@check
def refine():
    activate(can)
    p = facts["highlight"]["weights"]
    chosen = sorted(range(len(p)), key=lambda i: p[i])[:4]  # the four least highlighted vertices
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="DESELECT")
    object_mode()
    for i in chosen:
        can.data.vertices[i].select = True
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.hl.refine(mode="INCLUDE", options="--guidance none --iterations 5", wait=True)
    mode = can.mode
    object_mode()
    return {"chosen": chosen, "run": can["hl_run"], "weights": weights(can, "hl:lid"), "mode_after": mode}


@check
def bad_inputs():
    cases = {}

    def case(name, obj, call):
        if obj is not None:
            activate(obj)
            before = snapshot(obj)
        else:
            object_mode()
            bpy.context.view_layer.objects.active = None
            before = None
        message = report_of(call)
        cases[name] = {"message": message, "before": before, "after": snapshot(obj) if obj is not None else None}

    path = prefs.hl_path
    prefs.hl_path = "/nonexistent/bin/hl"
    case("hl_not_found", can, lambda: bpy.ops.hl.highlight(region="lid", options=TINY, wait=True))
    prefs.hl_path = path
    case("no_mesh", None, lambda: bpy.ops.hl.highlight(region="lid", options=TINY, wait=True))
    bpy.ops.object.camera_add()
    case("not_a_mesh", bpy.context.active_object, lambda: bpy.ops.hl.highlight(region="lid", wait=True))
    case("empty_prompt", can, lambda: bpy.ops.hl.highlight(region="   ", options=TINY, wait=True))
    case("offline_clip", can, lambda: bpy.ops.hl.highlight(
        region="lid", options="--clip ViT-B-32:openai --iterations 2 --bank-size 8 --primary-view 0,0", wait=True))
    cube["hl_run"] = facts["highlight"]["run"]  # a run of another mesh recorded on the cube
    case("refine_other_mesh", cube, lambda: bpy.ops.hl.refine(mode="INCLUDE", wait=True))
    del cube["hl_run"]
    case("refine_nothing_selected", can, lambda: (bpy.ops.object.mode_set(mode="EDIT"),
                                                  bpy.ops.mesh.select_all(action="DESELECT"),
                                                  bpy.ops.hl.refine(mode="INCLUDE", wait=True)))
    case("refine_no_run", cube, lambda: bpy.ops.hl.refine(mode="INCLUDE", wait=True))
    case("segment_no_parts", can, lambda: bpy.ops.hl.segment(regions=" , ", wait=True))
    case("stylize_empty_prompt", can, lambda: bpy.ops.hl.stylize(prompt="", wait=True))
    case("bad_options", can, lambda: bpy.ops.hl.highlight(region="lid", options="--seed '3", wait=True))
    return cases


@check
def segment():
    activate(can)
    bpy.ops.hl.segment(regions="top, bottom", object="can", options=TINY, wait=True)
    mesh = can.data
    return {"out": can["hl_segmentation"], "materials": [m.name for m in mesh.materials],
            "material_colors": [list(m.diffuse_color) for m in mesh.materials],
            "material_index": [p.material_index for p in mesh.polygons],
            "polygons": [list(p.vertices) for p in mesh.polygons],
            "groups": {g.name: [i for i, w in enumerate(weights(can, g.name)) if w is not None]
                       for g in can.vertex_groups if g.name in ("hl:top", "hl:bottom")}}


if STYLIZE:
    @check
    def stylize():
        activate(can)
        basis = coordinates(can)
        bpy.ops.hl.stylize(prompt="wooden", options="--clip hl-tiny:random --iterations 2", wait=True)
        mesh = can.data
        keys = mesh.shape_keys.key_blocks
        return {"run": can["hl_style_run"], "keys": [k.name for k in keys], "value": keys["hl:wooden"].value,
                "key_co": [c for d in keys["hl:wooden"].data for c in d.co], "basis_before": basis,
                "basis_after": [c for d in keys["Basis"].data for c in d.co],
                "colors": [c for d in mesh.color_attributes["hl:style"].data for c in d.color]}

with open(FACTS, "w") as f:
    json.dump(facts, f)
