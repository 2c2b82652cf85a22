"""The sidebar panel (3D viewport, tab "hl") and the settings it edits (``scene.hl``)."""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    StringProperty,
)

from . import results
from .jobs import UserError
from .operators import PRECISIONS, PRESETS, RUNNING


def _threshold_changed(settings, context) -> None:
    """The slider re-selects p >= t in Edit Mode."""
    obj = context.active_object
    if obj is None or obj.type != "MESH" or obj.mode != "EDIT" or not obj.get("hl_group"):
        return
    try:
        results.select_by_weight(obj, obj["hl_group"], settings.threshold)
    except UserError:
        pass


class HLSettings(bpy.types.PropertyGroup):
    object: StringProperty(name="Object name", default="",
                           description="What the mesh is, for the prompt (empty: the Blender object's name)")
    region: StringProperty(name="Region", default="", description="What to highlight, e.g. shinguards")
    preset: EnumProperty(name="Preset", items=PRESETS, default="paper")
    iterations: IntProperty(name="Iterations", default=0, min=0, description="Optimisation steps (0: the preset's)")
    clip: StringProperty(name="CLIP", default="",
                         description="CLIP model, ARCH:PRETRAINED (e.g. ViT-B-32:openai); empty: hl's auto")
    precision: EnumProperty(name="Precision", items=PRECISIONS, default="auto")
    seed: IntProperty(name="Seed", default=0, min=0)
    options: StringProperty(name="Options", default="",
                            description="More hl options, as on the command line, e.g. --views 8")
    threshold: FloatProperty(name="Threshold", default=0.5, min=0.0, max=1.0, update=_threshold_changed,
                             description="In Edit Mode, select the vertices with p at least this")
    regions: StringProperty(name="Parts", default="", description="Parts, separated by commas, e.g. head, body, legs")
    refine_iterations: IntProperty(name="Iterations", default=0, min=0,
                                   description="Refinement steps (0: hl refine's default, 200)")
    style_prompt: StringProperty(name="Style", default="", description="The style, e.g. a wooden chair")
    style_within: BoolProperty(name="Within the highlight", default=False,
                               description="Stylize only the highlighted region")


def _mesh(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "MESH" else None


class HL_PT_highlight(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "hl"
    bl_label = "Highlight by text"

    def draw(self, context):
        layout, s, obj = self.layout, context.scene.hl, _mesh(context)
        if obj is None:
            layout.label(text="Select a mesh object", icon="INFO")
            return
        job = RUNNING.get(obj.name)
        if job is not None:
            box = layout.box()
            box.label(text=job.label, icon="TIME")
            if hasattr(box, "progress"):  # Blender 4.0+
                box.progress(factor=job.fraction, text=f"{job.done}/{job.total}" if job.total else "starting")
            else:
                box.label(text=f"{job.fraction:.0%}: iteration {job.done}/{job.total}" if job.total else "starting...")
            if job.similarity is not None:
                box.label(text=f"CLIP similarity {job.similarity:.3f}")
            box.operator("hl.cancel", icon="CANCEL", text="Stopping..." if job.cancels else "Stop (Esc)")
        col = layout.column()
        col.use_property_split, col.use_property_decorate = True, False
        col.enabled = job is None
        col.prop(s, "object", text="Object")
        col.prop(s, "region")
        col.prop(s, "preset")
        col.prop(s, "iterations")
        col.prop(s, "clip")
        col.prop(s, "precision")
        col.prop(s, "seed")
        col.prop(s, "options")
        col.operator("hl.highlight", icon="BRUSH_DATA")
        if obj.get("hl_resumable"):
            row = layout.row()
            row.enabled = job is None
            row.operator("hl.resume", icon="PLAY", text=f"Resume {Path(obj['hl_resumable']).name}")
        if obj.get("hl_group"):
            box = layout.box()
            box.label(text=f"{obj['hl_group']}  ({Path(obj.get('hl_run', '')).name})", icon="GROUP_VERTEX")
            box.prop(s, "threshold", slider=True)
            box.operator("hl.select", icon="RESTRICT_SELECT_OFF")
        layout.operator("hl.open_run", icon="FILE_FOLDER", text="Open Run...")


class HL_PT_segment(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "hl"
    bl_label = "Segment"
    bl_parent_id = "HL_PT_highlight"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        obj = _mesh(context)
        col = self.layout.column()
        col.enabled = obj is not None and obj.name not in RUNNING
        col.prop(context.scene.hl, "regions")
        col.operator("hl.segment", icon="MOD_EXPLODE")


class HL_PT_refine(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "hl"
    bl_label = "Refine by selection"
    bl_parent_id = "HL_PT_highlight"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        obj = _mesh(context)
        col = self.layout.column()
        col.enabled = obj is not None and bool(obj.get("hl_run")) and obj.name not in RUNNING
        col.label(text="Edit Mode selection:")
        row = col.row(align=True)
        row.operator("hl.refine", text="Put in", icon="ADD").mode = "INCLUDE"
        row.operator("hl.refine", text="Take out", icon="REMOVE").mode = "EXCLUDE"
        col.prop(context.scene.hl, "refine_iterations")


class HL_PT_stylize(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "hl"
    bl_label = "Stylize"
    bl_parent_id = "HL_PT_highlight"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        obj, s = _mesh(context), context.scene.hl
        col = self.layout.column()
        col.enabled = obj is not None and obj.name not in RUNNING
        col.prop(s, "style_prompt")
        row = col.row()
        row.enabled = obj is not None and bool(obj.get("hl_run"))
        row.prop(s, "style_within")
        col.operator("hl.stylize", icon="SHADING_TEXTURE")


CLASSES = (HLSettings, HL_PT_highlight, HL_PT_segment, HL_PT_refine, HL_PT_stylize)
