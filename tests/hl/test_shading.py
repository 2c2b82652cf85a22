"""One scatter for all views equals composing the views one by one; the anchor table gathers the right values."""

import numpy as np
import pytest
import torch

from hl.anchors import build_anchors
from hl.config import RenderConfig
from hl.raster import Rasterizer
from hl.shading import Shader, anchor_values_to_pixels
from hl.views import make_view


def views_of(V, F, render, budget=None, angles=((0.0, 0.2), (2.0, -0.4), (4.0, 0.9)), device=torch.device("cpu")):
    anchors = build_anchors(V, F, budget)
    raster = Rasterizer(V, F, "torch")
    return anchors, [make_view(raster, anchors, a, render, device) for a in angles]


def compose_one_by_one(render, pixel_p, views):
    """Reference: each view's image on its own, white with its covered pixels coloured, then pooled."""
    device = pixel_p[0].device
    base, highlight = torch.tensor(render.base_color, device=device), torch.tensor(render.highlight_color, device=device)
    size = render.resolution * render.supersample
    images = []
    for p, view in zip(pixel_p, views):
        image = torch.ones(3, size * size, dtype=p.dtype, device=device)
        for c in range(3):
            image[c, view.pixels.long()] = view.shade.to(p.dtype) * (base[c] + p * (highlight[c] - base[c]))
        images.append(image.reshape(3, size, size))
    batch = torch.stack(images)
    return torch.nn.functional.avg_pool2d(batch, render.supersample) if render.supersample > 1 else batch


@pytest.mark.parametrize("supersample", [1, 2])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_one_scatter_equals_per_view_composition(sphere, supersample, dtype, device):
    V, F = sphere
    render = RenderConfig(resolution=32, supersample=supersample)
    _, views = views_of(V * np.array([0.9, 0.4, 0.6]) + np.array([0.1, 0.0, 0.0]), F, render,  # no symmetry
                        device=device)
    assert len({len(v.pixels) for v in views}) > 1  # views of different coverage
    assert all(v.pixels.device.type == device.type and v.ids.device.type == device.type for v in views)
    torch.manual_seed(0)
    p = [torch.rand(len(v.pixels), dtype=dtype).to(device).requires_grad_(True) for v in views]
    ours = Shader(render, device).compose(p, views)
    q = [x.detach().clone().requires_grad_(True) for x in p]
    theirs = compose_one_by_one(render, q, views)
    assert ours.dtype == dtype and ours.shape == (3, 3, 32, 32) and ours.device.type == device.type
    assert torch.allclose(ours, theirs, atol=1e-6)
    weights = torch.randn_like(ours)
    (ours * weights).sum().backward()
    (theirs * weights).sum().backward()
    for a, b in zip(p, q):
        assert torch.allclose(a.grad, b.grad, atol=1e-6)


def test_anchor_table_gathers_the_union_values():
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=4)  # 2562 vertices: a budget of 500 makes real anchors
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    anchors, views = views_of(V, F, RenderConfig(resolution=40), budget=500, angles=((0.0, 0.1), (0.5, 0.3)))
    assert not anchors.exact
    n = len(anchors.points)
    union = torch.unique(torch.cat([v.anchors for v in views]))
    assert len(union) < n  # two nearby views do not see every anchor
    everywhere = torch.rand(n, dtype=torch.float64)
    from_union = anchor_values_to_pixels(views, everywhere[union], union, n)
    from_all = anchor_values_to_pixels(views, everywhere, torch.arange(n), n)
    for view, a, b in zip(views, from_union, from_all):
        expected = (everywhere[view.ids.long()] * view.weight.double()).sum(1)
        assert torch.allclose(a, expected) and torch.allclose(b, expected)
