"""Editing operations on a mesh with per-vertex probabilities.

Every operation is a plain function ``op(hm, ...) -> HighlightedMesh``
(see ``hl.highlighted_mesh.HighlightedMesh``), so they chain from Python::

    from edits import subdivide, extrude, select
    out = select(extrude(subdivide(hm, 1), 0.02))

and each is registered as a plugin in the entry-point group ``hl.edits``,
which is how the ``hl-edit`` command finds them (see :mod:`edits.plugin`).
"""

from .carry import closest_point_probabilities, closest_points, probabilities_at
from .compose import compose, load_labels
from .decimate import decimate
from .delete import delete
from .extrude import extrude, vertex_normals
from .look import Look
from .plugin import ENTRY_POINT_GROUP, EditPlugin, discover, get_plugin
from .remesh import remesh
from .select import select
from .stretch import stretch
from .style import style
from .subdivide import subdivide
from .transfer import transfer, transfer_to_file

__all__ = [
    "ENTRY_POINT_GROUP", "EditPlugin", "discover", "get_plugin",
    "extrude", "stretch", "delete", "select", "subdivide", "remesh", "decimate", "transfer",
    "transfer_to_file", "vertex_normals", "closest_point_probabilities", "probabilities_at",
    "style", "compose", "load_styled", "load_labels", "Look", "StyledMesh", "StyledHighlightedMesh", "closest_points",
]

#: Exported on first use: they import torch (through hl.highlighted_mesh), which `hl-edit --help` must not.
_LAZY = {"StyledMesh": "edits.styled", "StyledHighlightedMesh": "edits.styled", "load_styled": "edits.styled"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'edits' has no attribute '{name}'")
