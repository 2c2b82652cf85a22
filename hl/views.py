"""The bank of pre-rasterised views the optimisation draws from.

Geometry never changes, so ``bank_size`` views sampled around the primary
view are rasterised once, each into the pixel -> anchor gather it needs.
Each iteration draws ``n_views`` of them; a bank size of 0 rasterises
fresh views every iteration instead (slower, same distribution). A *lazy*
bank has the same views but rasterises each one when it is first drawn: a
short optimisation (a refinement by clicks, a few dozen draws) pays only for
the views it uses, and draws exactly what the full bank would have given.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .anchors import Anchors
from .camera import camera_from_view, sample_views
from .config import RenderConfig, ViewConfig
from .raster import GBuffer, Rasterizer


@dataclass
class View:
    """One rasterised view, as tensors on the optimisation device.

    Attributes
    ----------
    angles : (2,) float64, azimuth and elevation
    pixels : (k,) int32, covered pixels (row-major, at the raster resolution)
    shade : (k,) float32
    anchors : (u,) int64, anchors this view reads (sorted, unique)
    ids : (k, A) int32, per pixel, the anchor ids it reads
    weight : (k, A) float32
    fid : (k,) int32 and bary : (k, 3) float32, or None
        Kept for rendering per-vertex values exactly when the anchors are
        not the vertices (otherwise ``ids`` and ``weight`` are already the
        face's vertices and barycentrics).
    """

    angles: np.ndarray
    pixels: torch.Tensor
    shade: torch.Tensor
    anchors: torch.Tensor
    ids: torch.Tensor
    weight: torch.Tensor
    fid: torch.Tensor | None
    bary: torch.Tensor | None

    def vertex_weights(self, F: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per pixel, the seen face's vertex ids (k, 3) int32 or int64 and barycentrics (k, 3) float32."""
        if self.fid is None:
            return self.ids, self.weight
        return F[self.fid], self.bary


def make_view(rasterizer: Rasterizer, anchors: Anchors, angles, render: RenderConfig,
              device: torch.device) -> View:
    """Rasterise one view and precompute its anchor gather."""
    camera = camera_from_view(float(angles[0]), float(angles[1]), render.radius, render.fov)
    g: GBuffer = rasterizer(camera, render.resolution * render.supersample)
    index, weight = anchors.pixel_weights(rasterizer.F, g.fid, g.bary, g.points)

    def t(a, dtype):
        return torch.as_tensor(np.ascontiguousarray(a), dtype=dtype, device=device)

    exact = anchors.exact
    return View(np.asarray(angles, np.float64), t(g.pixels, torch.int32), t(g.shade, torch.float32),
                t(np.unique(index), torch.int64), t(index, torch.int32), t(weight, torch.float32),
                None if exact else t(g.fid, torch.int32), None if exact else t(g.bary, torch.float32))


class ViewBank:
    """Views sampled around the primary view, rasterised once.

    Parameters
    ----------
    rasterizer : Rasterizer
    anchors : Anchors
    primary : (azimuth, elevation)
    views, render : ViewConfig, RenderConfig
    seed : int
        Seeds the bank's view angles.
    device : torch.device
    progress : bool
        Show a progress bar while rasterising.
    lazy : bool
        Rasterise each view when it is first drawn instead of all of them now (same views, same draws).
    """

    def __init__(self, rasterizer: Rasterizer, anchors: Anchors, primary, views: ViewConfig,
                 render: RenderConfig, seed: int, device: torch.device, progress: bool = False,
                 lazy: bool = False):
        self.rasterizer, self.anchors, self.primary = rasterizer, anchors, tuple(primary)
        self.config, self.render, self.device = views, render, device
        self.angles = np.zeros((0, 2))
        self._views: list[View | None] = []
        if views.bank_size:
            self.angles = sample_views(views.bank_size, self.primary, views.azim_std, views.elev_std,
                                       np.random.default_rng(seed))
            self._views = [None] * len(self.angles)
            if not lazy:
                from tqdm.auto import tqdm

                for i in tqdm(range(len(self.angles)), desc="rasterising views", disable=not progress, leave=False):
                    self.view(i)

    @property
    def views(self) -> list[View]:
        """Every view of the bank (a lazy bank rasterises the ones not drawn yet now)."""
        return [self.view(i) for i in range(len(self._views))]

    @property
    def rasterised(self) -> int:
        """How many of the bank's views are rasterised so far."""
        return sum(v is not None for v in self._views)

    def view(self, i: int) -> View:
        """The bank's view ``i``, rasterised on first use."""
        if self._views[i] is None:
            self._views[i] = make_view(self.rasterizer, self.anchors, self.angles[i], self.render, self.device)
        return self._views[i]

    def draw(self, generator: torch.Generator) -> list[View]:
        """``n_views`` views for one iteration (bank entries, or fresh ones when the bank is empty)."""
        n = self.config.n_views
        if self._views:
            picks = torch.randint(len(self._views), (n,), generator=generator).tolist()
            return [self.view(i) for i in picks]
        azim = torch.randn(n, generator=generator, dtype=torch.float64) * self.config.azim_std + self.primary[0]
        elev = torch.randn(n, generator=generator, dtype=torch.float64) * self.config.elev_std + self.primary[1]
        return [make_view(self.rasterizer, self.anchors, (a, e), self.render, self.device)
                for a, e in zip(azim.tolist(), elev.tolist())]
