"""``hl view``: a local web viewer for runs, segmentations and edited meshes, on viser.

::

    from hl.viewer import Viewer, load_item
    viewer = Viewer([load_item("runs/cow-hat")])     # serves http://127.0.0.1:8080/
    viewer.url
    viewer.stop()

Modules: :mod:`~hl.viewer.items` reads what is shown, :mod:`~hl.viewer.scene` draws one item,
:mod:`~hl.viewer.app` is the page (scene + panel), :mod:`~hl.viewer.picking` turns a click into a
vertex, :mod:`~hl.viewer.live` follows runs in progress, :mod:`~hl.viewer.export` writes the mask,
:mod:`~hl.viewer.refine_job` runs ``hl.refine`` for the Refine button, :mod:`~hl.viewer.cameras` the
run's cameras, :mod:`~hl.viewer.colors` the colour modes, :mod:`~hl.viewer.server` the web server's
address, :mod:`~hl.viewer.cli` the command. viser is imported on first use only.
"""

from importlib import import_module

_EXPORTS = {"Viewer": "hl.viewer.app", "Item": "hl.viewer.items", "load_item": "hl.viewer.items"}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'hl.viewer' has no attribute {name!r}")
