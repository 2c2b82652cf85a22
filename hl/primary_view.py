"""The primary view: the view of a 360-degree ring whose render the guidance scores highest.

Shared by every optimisation that samples views around a primary view
(``hl highlight``, ``hl stylize``): each renders its mesh as the loop will
first see it (gray for a highlight, the untouched style for a stylization)
and hands the images to :func:`choose_primary_view`.
"""

from __future__ import annotations

import logging
import math
from typing import Callable

import numpy as np
import torch

from .camera import ring_views

log = logging.getLogger("hl")


def choose_primary_view(views, render: Callable[[np.ndarray], torch.Tensor],
                        score: Callable[[torch.Tensor], np.ndarray | None]) -> tuple[float, float]:
    """The configured primary view, or the best-scoring ring view; recorded in ``views.primary_view``.

    Parameters
    ----------
    views : ViewConfig or StyleViewConfig
        Uses ``primary_view``, ``ring_views`` and ``ring_elevation``; ``primary_view`` is set here.
    render : callable((k, 2) float64 angles) -> (k, 3, R, R) float32 images
        The mesh from the ring's views.
    score : callable(images) -> (k,) scores or None
        The guidance's preference (None: no preference, the view (0, 0) is taken).

    Returns
    -------
    (azimuth, elevation) : radians
    """
    if views.primary_view is not None:
        return tuple(views.primary_view)
    ring = ring_views(views.ring_views, views.ring_elevation)
    with torch.no_grad():
        scores = score(render(ring))
    best = (0.0, 0.0) if scores is None else tuple(float(x) for x in ring[int(np.argmax(scores))])
    if scores is not None:
        log.info("primary view: azimuth %.0f deg, elevation %.0f deg (best of %d ring views)",
                 math.degrees(best[0]), math.degrees(best[1]), len(ring))
    views.primary_view = best
    return best
