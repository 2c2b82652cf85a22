"""hl in Blender: highlight, segment, refine and stylize meshes by text.

The add-on runs hl's commands (``hl highlight``, ``hl-segment``, ``hl refine``,
``hl stylize``) as subprocesses and maps their per-vertex results back by
index; it imports nothing of hl (Blender's Python has no torch). Sidebar tab
"hl" in the 3D viewport; every button is also an operator for scripts:
``bpy.ops.hl.highlight(region="shinguards", wait=True)``.
"""

bl_info = {
    "name": "hl: highlight by text",
    "author": "the hl authors",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "3D Viewport > Sidebar > hl",
    "description": "Highlight, segment, refine and stylize regions named in text (3D Highlighter)",
    "category": "Mesh",
}

import bpy

from . import operators, panel, prefs

_CLASSES = (prefs.HLPreferences, *operators.CLASSES, *panel.CLASSES)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.hl = bpy.props.PointerProperty(type=panel.HLSettings)


def unregister():
    operators.stop_all()
    del bpy.types.Scene.hl
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
