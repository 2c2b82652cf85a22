"""The add-on's preferences: where ``hl`` is, and where runs go."""

from __future__ import annotations

import json
from pathlib import Path

import bpy
from bpy.props import StringProperty

#: Written into the zip by ``hl blender-addon``: {"hl": absolute path of the hl that wrote it}.
DEFAULTS_FILE = Path(__file__).with_name("defaults.json")


def default_hl() -> str:
    """The ``hl`` recorded by ``hl blender-addon``, else ``hl`` (looked up on PATH)."""
    try:
        return str(json.loads(DEFAULTS_FILE.read_text(encoding="utf-8"))["hl"])
    except (OSError, ValueError, KeyError, TypeError):
        return "hl"


class HLPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    hl_path: StringProperty(name="hl executable", subtype="FILE_PATH", default=default_hl(),
                            description="The hl command (hl-segment is taken from the same folder)")
    runs_folder: StringProperty(name="Runs folder", subtype="DIR_PATH", default="",
                                description="Where runs are written (empty: hl_runs/ beside the saved .blend "
                                            "file, else hl_runs/ in your home folder)")

    def draw(self, context):
        self.layout.prop(self, "hl_path")
        self.layout.prop(self, "runs_folder")
