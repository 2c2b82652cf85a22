"""hl: localise regions on 3D meshes from text (3D Highlighter, CVPR 2023).

The core turns (mesh, text) into a probability per vertex::

    import hl
    mesh = hl.load_mesh("dog.obj")
    result = hl.highlight(mesh, object="dog", region="hat")
    result.probabilities          # (n,) float32 in [0, 1], input vertex order
    result.field.query(points)    # the field anywhere, original coordinates
    result.mesh                   # HighlightedMesh: what edits and segmentation take

    styled = hl.stylize(mesh, prompt="a dog made of bricks")   # Text2Mesh's colours + displacement
    styled.colors, styled.displacement, styled.V                # what hl-edit style/compose take

Heavy modules (torch, open_clip) load on first use, so importing hl is cheap.
"""

from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "InputError": "hl.errors",
    "Mesh": "hl.mesh",
    "load_mesh": "hl.mesh",
    "validate_mesh": "hl.mesh",
    "HighlightedMesh": "hl.highlighted_mesh",
    "HighlightField": "hl.field",
    "Normalizer": "hl.normalize",
    "HighlightConfig": "hl.config",
    "preset": "hl.config",
    "highlight": "hl.highlighter",
    "resume": "hl.highlighter",
    "Highlight": "hl.highlighter",
    "Highlighter": "hl.highlighter",
    "Interrupted": "hl.loop",
    "ClipGuidance": "hl.guidance",
    "TargetGuidance": "hl.guidance",
    "load_clip": "hl.clip_model",
    "load_run": "hl.run_dir",
    "load_probabilities": "hl.probabilities",
    "render_grid": "hl.render",
    "refine": "hl.refine",
    "stylize": "hl.stylize",
    "Stylization": "hl.stylize.stylizer",
    "StyleField": "hl.stylize.field",
    "StyleConfig": "hl.stylize.config",
    "style_preset": "hl.stylize.config",
    "StyleTargetGuidance": "hl.stylize.guidance",
    "example_mesh": "hl.example_meshes",
    "show": "hl.viewer.notebook",
    "threshold_slider": "hl.viewer.notebook",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'hl' has no attribute {name!r}")


def __dir__():
    return __all__
