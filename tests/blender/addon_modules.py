"""Load the add-on's plain-Python modules (no bpy) in hl's venv, by file, without the package's __init__."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ADDON = Path(__file__).resolve().parents[2] / "hl" / "blender" / "addon"


def load(name: str):
    """``hl/blender/addon/<name>.py`` as a module (``npy``, ``meshio``, ``jobs``: they import no bpy)."""
    key = f"_hl_addon_{name}"
    if key in sys.modules:
        return sys.modules[key]
    spec = importlib.util.spec_from_file_location(key, ADDON / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module
    spec.loader.exec_module(module)
    return module
