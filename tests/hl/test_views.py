"""hl.views.ViewBank: a lazy bank rasterises only what it draws, and draws what the full bank would."""

import numpy as np
import torch
import trimesh

from hl.anchors import build_anchors
from hl.config import preset
from hl.normalize import Normalizer
from hl.raster import Rasterizer
from hl.views import ViewBank


def test_a_lazy_bank_draws_the_same_views_and_rasterises_only_those():
    m = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    unit = Normalizer.fit(V, "y").to_unit(V)
    config = preset("paper")
    config.views.bank_size, config.render.resolution = 32, 32
    raster, anchors = Rasterizer(unit, F), build_anchors(unit, F, config.optim.field_budget)

    def bank(lazy):
        return ViewBank(raster, anchors, (0.3, 0.1), config.views, config.render, 7, torch.device("cpu"), lazy=lazy)

    full, lazy = bank(False), bank(True)
    assert full.rasterised == 32 and lazy.rasterised == 0
    a, b = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    for _ in range(2):  # 2 draws of 5 views: at most 10 of the 32 rasterised
        for u, v in zip(full.draw(a), lazy.draw(b)):
            assert np.array_equal(u.angles, v.angles)
            assert torch.equal(u.pixels, v.pixels) and torch.equal(u.weight, v.weight)
    assert 1 <= lazy.rasterised <= 10
    assert len(lazy.views) == 32 and lazy.rasterised == 32  # asking for all of them rasterises the rest
