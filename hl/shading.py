"""Differentiable shading: per-pixel probabilities -> RGB images.

A covered pixel is ``shade * (G + p * (H - G))`` (gray G, highlighter H),
the background is white. The only differentiable work per iteration is the
gather from field values to pixels and the scatter of pixel colours into the
batch of images, both done here, once for all views of an iteration.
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
        """Images (B, 3, R, R) in [0, 1], of ``pixel_p[b].dtype``, from per-view pixel probabilities (k_b,).

        All views' covered pixels are coloured together and scattered, with one
        index, straight into a white (B, 3, R, R) batch (one gather in the
        backward pass, not one per view and channel, and no transposing copy).
        """
        p = torch.cat(pixel_p)
        dtype, b, n = p.dtype, len(views), self.size * self.size
        shade = torch.cat([v.shade for v in views]).to(dtype)
        base, highlight = self.base.to(dtype), self.highlight.to(dtype)
        color = shade * (base[:, None] + p * (highlight - base)[:, None])  # (3, K)
        # pixel j of view i, channel c sits at (i * 3 + c) * n + j of the flat batch
        where = torch.cat([v.pixels.long() + 3 * i * n for i, v in enumerate(views)])  # (K,), channel 0
        where = where + self._channel_offsets(n, where.device)  # (3, K)
        batch = self.background.to(dtype)[None, :, None].expand(b, 3, n).contiguous()
        batch = batch.view(-1).index_copy_(0, where.view(-1), color.view(-1)).view(b, 3, self.size, self.size)
        if self.render.supersample > 1:
            batch = nnf.avg_pool2d(batch, self.render.supersample)
        return batch

    def _channel_offsets(self, n: int, device: torch.device) -> torch.Tensor:
        return (torch.arange(3, device=device) * n)[:, None]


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
    if len(union) == n_anchors:  # every anchor evaluated: union is arange(M)
        at_anchors = values
    else:  # anchors no view reads stay 0; a (M,) table lets each view gather with its own anchor ids
        at_anchors = values.new_zeros(n_anchors).index_copy(0, union, values)
    return [_weighted_gather(at_anchors, v.ids, v.weight) for v in views]


def vertex_values_to_pixels(views: list[View], values: torch.Tensor, F: torch.Tensor) -> list[torch.Tensor]:
    """Per-view pixel values from per-vertex ``values`` (n,), interpolated exactly with barycentrics."""
    out = []
    for v in views:
        ids, bary = v.vertex_weights(F)
        out.append(_weighted_gather(values, ids, bary))
    return out


def _weighted_gather(values: torch.Tensor, index: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``sum_j weight[:, j] * values[index[:, j]]``, (k,) from values (U,), index (k, A) int32/int64 and weight (k, A).

    ``index_select`` rather than ``values[index]``: its backward is an
    ``index_add_``, which on CPU is deterministic without the slow sorting
    path that ``torch.use_deterministic_algorithms`` forces on indexing.
    """
    return (values.index_select(0, index.reshape(-1)).view(index.shape) * weight).sum(dim=1)
