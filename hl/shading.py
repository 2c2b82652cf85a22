"""Differentiable shading: per-pixel probabilities -> RGB images.

A covered pixel is ``shade * (G + p * (H - G))`` (gray G, highlighter H),
the background is white. The only differentiable work per iteration is the
gather from field values to pixels, done here.
"""

from __future__ import annotations

import torch
import torch.nn.functional as nnf

from .config import RenderConfig
from .views import View


class Shader:
    """Composes images from per-pixel probabilities for a fixed render setup."""

    def __init__(self, render: RenderConfig, device: torch.device):
        self.render = render
        self.size = render.resolution * render.supersample
        self.base = torch.tensor(render.base_color, dtype=torch.float32, device=device)
        self.highlight = torch.tensor(render.highlight_color, dtype=torch.float32, device=device)
        self.background = torch.tensor(render.background, dtype=torch.float32, device=device)

    def compose(self, pixel_p: list[torch.Tensor], views: list[View]) -> torch.Tensor:
        """Images (B, 3, R, R) float32 in [0, 1] from per-view pixel probabilities (k_b,)."""
        images = []
        for p, view in zip(pixel_p, views):
            base, highlight = self.base.to(p.dtype), self.highlight.to(p.dtype)
            color = view.shade[:, None].to(p.dtype) * (base + p[:, None] * (highlight - base))
            image = self.background.to(p.dtype)[:, None].expand(3, self.size * self.size).clone()
            image[:, view.pixels] = color.T
            images.append(image.reshape(3, self.size, self.size))
        batch = torch.stack(images)
        if self.render.supersample > 1:
            batch = nnf.avg_pool2d(batch, self.render.supersample)
        return batch


def anchor_values_to_pixels(views: list[View], values: torch.Tensor, union: torch.Tensor,
                            n_anchors: int) -> list[torch.Tensor]:
    """Per-view pixel probabilities from field values at the anchors ``union``.

    Parameters
    ----------
    views : list of View
    values : (U,) float32
        Field values at anchors ``union`` (sorted unique anchor ids, (U,) int64).
    n_anchors : int
        Total number of anchors M.
    """
    position = torch.full((n_anchors,), -1, dtype=torch.int64, device=union.device)
    position[union] = torch.arange(len(union), device=union.device)
    return [_weighted_gather(values, position[v.anchors][v.local], v.weight) for v in views]


def vertex_values_to_pixels(views: list[View], values: torch.Tensor, F: torch.Tensor) -> list[torch.Tensor]:
    """Per-view pixel values from per-vertex ``values`` (n,), interpolated exactly with barycentrics."""
    out = []
    for v in views:
        ids, bary = v.vertex_weights(F)
        out.append(_weighted_gather(values, ids, bary))
    return out


def _weighted_gather(values: torch.Tensor, index: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``sum_j weight[:, j] * values[index[:, j]]``, (k,) from values (U,), index and weight (k, A).

    ``index_select`` rather than ``values[index]``: its backward is an
    ``index_add_``, which on CPU is deterministic without the slow sorting
    path that ``torch.use_deterministic_algorithms`` forces on indexing.
    """
    return (values.index_select(0, index.reshape(-1)).view(index.shape) * weight).sum(dim=1)
