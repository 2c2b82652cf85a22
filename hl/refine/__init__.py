"""Refinement by clicks: fix a wrong region by marking vertices "in" or "out".

::

    import hl
    result = hl.refine("runs/dog-hat", include=[812, 813], exclude=[40], run_dir="runs/dog-hat-refined-1")
    result.probabilities[[812, 813, 40]]      # the clicks obeyed: >= 0.5, >= 0.5, < 0.5

The refinement continues the run's field with a click term
(:mod:`hl.refine.constraint`) on each clicked vertex and on what the surface
evidence gives it (:mod:`hl.refine.neighbourhood`: the wrong-side region it
landed in, its depth, creases), first alone, then optionally beside the
run's guidance, keeps the best field it checked, settles on the surface what
the network could not draw (:mod:`hl.refine.snap`), and writes a new
ordinary run directory; the source run is only read. Modules:

- :mod:`hl.refine.clicks`: checking ids, snapping points to vertices, merging with earlier clicks;
- :mod:`hl.refine.surface`: the mesh's edge graph with lengths and crease-grown costs;
- :mod:`hl.refine.neighbourhood`: which vertices a click constrains, and how strongly;
- :mod:`hl.refine.session`: what a click does not change, kept for the next refinement;
- :mod:`hl.refine.constraint`: the click term, as a guidance wrapped around the run's;
- :mod:`hl.refine.guard`: the best field checked, so a refinement is never worse than it fixes;
- :mod:`hl.refine.snap`: the offsets that make what the clicks decide hold (a
  :class:`~hl.field_correction.SurfaceCorrection` of the field);
- :mod:`hl.refine.refiner`: :func:`refine` itself and :class:`RefineConfig`;
- :mod:`hl.refine.cli`: ``hl refine``.

Heavy modules load on first use (``hl --help`` imports :mod:`hl.refine.cli`).
"""

import sys
import types
from importlib import import_module

_EXPORTS = {
    "refine": "hl.refine.refiner",
    "RefineConfig": "hl.refine.refiner",
    "refined_run_dir": "hl.refine.refiner",
    "ClickConstraint": "hl.refine.constraint",
    "click_targets": "hl.refine.neighbourhood",
    "snap_to_vertices": "hl.refine.clicks",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'hl.refine' has no attribute {name!r}")


def __dir__():
    return __all__


class _CallableModule(types.ModuleType):
    """Calling this package calls :func:`refine`.

    ``hl.refine`` is exported as the function, but importing any submodule
    (``hl.refine.cli`` for ``hl --help``, a viewer importing this package)
    makes Python bind the *package* to the name ``hl.refine``. So that
    ``hl.refine(run, include=...)`` works whatever was imported first, the
    package is callable too.
    """

    def __call__(self, *args, **kwargs):
        return self.refine(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
