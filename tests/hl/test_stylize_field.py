"""The style field: Text2Mesh's architecture, zero start, save/load/query in mesh units; the config."""

import json

import numpy as np
import pytest
import torch
from torch import nn

from hl.errors import InputError
from hl.normalize import Normalizer
from hl.stylize.config import StyleConfig, style_config_from_dict, style_config_to_dict, style_preset
from hl.stylize.field import StyleField, StyleMLP


def test_architecture_is_text2mesh_s():
    torch.manual_seed(0)
    mlp = StyleMLP()
    trunk = [m for m in mlp.trunk if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in trunk] == [(515, 256)] + [(256, 256)] * 4
    for branch, out in ((mlp.color, 3), (mlp.displacement, 1)):
        linears = [m for m in branch if isinstance(m, nn.Linear)]
        assert [(m.in_features, m.out_features) for m in linears] == [(256, 256), (256, 256), (256, out)]
        assert sum(isinstance(m, nn.ReLU) for m in branch) == 2
    assert mlp.features.B.shape == (3, 256)
    assert abs(float(mlp.features.B.std()) - 5.0) < 0.5  # sigma 5
    x = torch.rand(7, 3) * 2 - 1
    features = mlp.features(x)
    assert torch.equal(features[:, :3], x)  # the input is kept beside sin and cos


def test_first_render_is_the_input_in_gray_and_undisplaced():
    torch.manual_seed(1)
    colors, displacement = StyleMLP()(torch.rand(50, 3) * 2 - 1)
    assert torch.equal(colors, torch.full_like(colors, 0.5)) and torch.equal(displacement, torch.zeros(50))


def test_outputs_are_bounded_after_training_moves_them():
    torch.manual_seed(2)
    mlp = StyleMLP(width=32, depth=1, branch_depth=1, n_frequencies=16, max_displacement=0.1)
    for head in (mlp.color[-1], mlp.displacement[-1]):
        nn.init.normal_(head.weight, std=50.0)
    colors, displacement = mlp(torch.rand(500, 3) * 2 - 1)
    assert colors.min() >= 0 and colors.max() <= 1 and colors.std() > 0.2
    assert displacement.abs().max() <= 0.1 and displacement.abs().max() > 0.09


def test_save_load_query_is_exact_and_in_mesh_units(tmp_path):
    torch.manual_seed(3)
    rng = np.random.default_rng(1)
    V = rng.normal(size=(300, 3)) * [2, 1, 0.5] + [5, -1, 2]
    mlp = StyleMLP(width=32, depth=2, branch_depth=1, n_frequencies=32)
    for head in (mlp.color[-1], mlp.displacement[-1]):
        nn.init.normal_(head.weight, std=0.5)
    field = StyleField(mlp, Normalizer.fit(V, "z"), {"prompt": "a vase made of wood"})
    colors, displacement = field.query(V)
    assert colors.dtype == np.float32 and colors.shape == (300, 3)
    assert displacement.dtype == np.float32 and displacement.shape == (300,)
    field.save(tmp_path / "f")
    loaded = StyleField.load(tmp_path / "f")
    c2, d2 = loaded.query(V)
    assert np.array_equal(c2, colors) and np.array_equal(d2, displacement)
    assert loaded.meta["prompt"] == "a vase made of wood" and loaded.mlp.architecture() == mlp.architecture()
    # the same network in the frame of a mesh twice as big: same colours, displacement twice as long
    big = StyleField(mlp, Normalizer.fit(V * 2, "z"))
    c3, d3 = big.query(V * 2)
    assert np.allclose(c3, colors, atol=1e-6) and np.allclose(d3, 2 * displacement, rtol=1e-5, atol=1e-7)


def test_load_rejects_bad_files(tmp_path):
    with pytest.raises(InputError, match="no saved style field"):
        StyleField.load(tmp_path)
    StyleField(StyleMLP(width=8, depth=0, branch_depth=0, n_frequencies=4), Normalizer((0.0, 0.0, 0.0), 1.0)).save(
        tmp_path)
    record = json.loads((tmp_path / "style_field.json").read_text())
    bad = dict(record, mlp={**record["mlp"], "width": 16})
    (tmp_path / "style_field.json").write_text(json.dumps(bad))
    with pytest.raises(InputError, match="invalid style field weights"):
        StyleField.load(tmp_path)
    (tmp_path / "style_field.json").write_text(json.dumps(dict(record, format="hl.field")))
    with pytest.raises(InputError, match="invalid style field description"):
        StyleField.load(tmp_path)


def test_presets_and_config_round_trip():
    paper = style_preset("paper", prompt="a shoe made of cactus")
    assert (paper.optim.iterations, paper.optim.lr, paper.optim.lr_decay, paper.optim.decay_every) == (1500, 5e-4,
                                                                                                      0.9, 100)
    assert (paper.views.n_views, paper.images_per_iteration, paper.augment.crop_scale) == (5, 45, 0.1)
    assert (paper.field.sigma, paper.field.n_frequencies, paper.field.max_displacement) == (5.0, 256, 0.1)
    fast = style_preset("fast", prompt="x")
    assert fast.images_per_iteration == 25 and fast.optim.iterations == 500
    paper.views.primary_view = (0.5, 0.1)
    paper.within.mode, paper.within.source = "mask", "run runs/x"
    back = style_config_from_dict(json.loads(json.dumps(style_config_to_dict(paper))))
    assert back == paper and isinstance(back, StyleConfig)


def test_config_is_checked_strictly():
    data = style_config_to_dict(style_preset("paper", prompt="x"))
    with pytest.raises(InputError, match="unknown setting"):
        style_config_from_dict({**data, "colour": 1})
    with pytest.raises(InputError, match="expected an integer"):
        style_config_from_dict({**data, "optim": {**data["optim"], "iterations": "many"}})
    with pytest.raises(InputError, match="must not be null"):
        style_config_from_dict({**data, "prompt": None})
    with pytest.raises(InputError, match="prompt is empty"):
        style_preset("paper", prompt="  ").validate()
    with pytest.raises(InputError, match="unknown preset"):
        style_preset("slow")
    config = style_preset("paper", prompt="x")
    config.within.mode = "half"
    with pytest.raises(InputError, match="within mode"):
        config.validate()
