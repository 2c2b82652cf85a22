"""Stylization: text -> colours and geometric detail on a mesh, whole or inside a region (``hl stylize``).

::

    import hl
    result = hl.stylize("shoe.obj", prompt="a shoe made of cactus", run_dir="runs/shoe-cactus")
    result.colors, result.displacement      # (n, 3) float32 in [0, 1], (n,) float32 in mesh units
    result.V, result.F                      # the styled mesh: input vertices moved along their normals
    result.field.query(points)              # the style field anywhere (another meshing of the object)

    # localised in one step, with a highlight run of the same mesh
    hl.stylize("shoe.obj", prompt="a shoe made of cactus", within="runs/shoe-sole")

    # calibration without CLIP weights: fit a known style through the renderer
    hl.stylize(mesh, guidance=hl.StyleTargetGuidance(colors, displacement))

Text2Mesh's method (Michel et al., CVPR 2022), written for hl from the
method's description. Modules, one concept each:

- :mod:`hl.stylize.config`: :class:`StyleConfig` and the presets ``paper`` and ``fast``;
- :mod:`hl.stylize.field`: the network (:class:`StyleMLP`) and the saved field (:class:`StyleField`);
- :mod:`hl.stylize.render`: the displaced mesh, ray cast and shaded with gradients;
- :mod:`hl.stylize.guidance`: the CLIP loss and :class:`StyleTargetGuidance`;
- :mod:`hl.stylize.within`: localised stylization (the region and the input's own look);
- :mod:`hl.stylize.stylizer`: :class:`Stylizer`, :func:`stylize`, :func:`resume`;
- :mod:`hl.stylize.outputs`: the run directory;
- :mod:`hl.stylize.cli`: ``hl stylize``.

Heavy modules load on first use (``hl --help`` imports :mod:`hl.stylize.cli`).
"""

import sys
import types
from importlib import import_module

_EXPORTS = {
    "stylize": "hl.stylize.stylizer",
    "resume": "hl.stylize.stylizer",
    "Stylization": "hl.stylize.stylizer",
    "Stylizer": "hl.stylize.stylizer",
    "StyleField": "hl.stylize.field",
    "StyleMLP": "hl.stylize.field",
    "StyleConfig": "hl.stylize.config",
    "style_preset": "hl.stylize.config",
    "StyleClipGuidance": "hl.stylize.guidance",
    "StyleTargetGuidance": "hl.stylize.guidance",
    "load_stylize_run": "hl.stylize.outputs",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'hl.stylize' has no attribute {name!r}")


def __dir__():
    return __all__


class _CallableModule(types.ModuleType):
    """Calling this package calls :func:`stylize` (as ``hl.refine`` does for its package).

    ``hl.stylize`` is exported as the function, but importing any submodule
    (``hl.stylize.cli`` for ``hl --help``) binds the *package* to the name
    ``hl.stylize``; so that ``hl.stylize(mesh, prompt=...)`` works whatever
    was imported first, the package is callable too.
    """

    def __call__(self, *args, **kwargs):
        return self.stylize(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
