"""The field and its frame: save/load, querying in original coordinates, config round trips."""

import json

import numpy as np
import pytest
import torch

from hl.config import config_from_dict, config_to_dict, preset
from hl.errors import InputError
from hl.field import FieldMLP, HighlightField
from hl.normalize import UP_AXES, Normalizer


def test_normalizer_maps_into_unit_sphere_and_back():
    rng = np.random.default_rng(0)
    V = rng.normal(size=(500, 3)) * [3, 1, 0.5] + [10, -4, 2]
    for up in UP_AXES:
        n = Normalizer.fit(V, up)
        U = n.to_unit(V)
        assert np.isclose(np.linalg.norm(U, axis=1).max(), 1.0)
        assert np.allclose(n.from_unit(U), V)
        assert np.isclose(np.linalg.det(n.rotation), 1.0)


def test_up_axis_is_turned_to_plus_y():
    V = np.array([[0, 0, 0], [0, 0, 1.0], [0.1, 0, 0]])
    assert Normalizer.fit(V, "z").to_unit(V)[1, 1] > Normalizer.fit(V, "z").to_unit(V)[0, 1]
    assert Normalizer.fit(V, "-z").to_unit(V)[1, 1] < Normalizer.fit(V, "-z").to_unit(V)[0, 1]


def test_field_save_load_query_is_exact(tmp_path):
    torch.manual_seed(3)
    V = np.random.default_rng(1).normal(size=(200, 3)) * 5 + 1
    field = HighlightField(FieldMLP(32, 2), Normalizer.fit(V, "z"), {"region": "hat"})
    before = field.query(V)
    field.save(tmp_path / "f")
    loaded = HighlightField.load(tmp_path / "f")
    assert np.array_equal(loaded.query(V), before)
    assert loaded.meta["region"] == "hat" and loaded.normalizer == field.normalizer
    assert before.dtype == np.float32 and np.all((before >= 0) & (before <= 1))
    # the field depends on the frame: the same network in another frame answers differently
    other = HighlightField(loaded.mlp, Normalizer.fit(V * 2, "z"))
    assert not np.allclose(other.query(V), before)


def test_field_load_rejects_bad_files(tmp_path):
    with pytest.raises(InputError, match="no saved field"):
        HighlightField.load(tmp_path)
    HighlightField(FieldMLP(8, 1), Normalizer((0.0, 0.0, 0.0), 1.0)).save(tmp_path)
    record = json.loads((tmp_path / "field.json").read_text())
    record["normalizer"]["scale"] = -1
    (tmp_path / "field.json").write_text(json.dumps(record))
    with pytest.raises(InputError, match="normaliser"):
        HighlightField.load(tmp_path)


def test_the_clicks_start_is_saved_with_the_field_and_a_damaged_one_refused(tmp_path):
    start = np.random.default_rng(2).random(203) > 0.6  # not a multiple of 8: the packed bits' tail
    field = HighlightField(FieldMLP(8, 1), Normalizer((0.0, 0.0, 0.0), 1.0), click_start=start)
    field.save(tmp_path / "f")
    loaded = HighlightField.load(tmp_path / "f")
    assert loaded.click_start.dtype == bool and np.array_equal(loaded.click_start, start)
    assert json.loads((tmp_path / "f" / "field.json").read_text())["version"] == 3
    assert loaded.correction is None
    plain = HighlightField(FieldMLP(8, 1), Normalizer((0.0, 0.0, 0.0), 1.0))
    plain.save(tmp_path / "g")
    assert HighlightField.load(tmp_path / "g").click_start is None
    record = json.loads((tmp_path / "f" / "field.json").read_text())
    record["click_start"]["vertices"] = 300  # more vertices than the bits hold
    (tmp_path / "f" / "field.json").write_text(json.dumps(record))
    with pytest.raises(InputError, match="invalid clicks' start"):
        HighlightField.load(tmp_path / "f")


def test_an_output_of_another_meshing_drops_the_clicks_start(tmp_path):
    """The start is per vertex of the mesh the clicks were made on: an edit's field sidecar keeps it only there."""
    import trimesh

    from hl.highlighted_mesh import HighlightedMesh

    ball = trimesh.creation.icosphere(subdivisions=1)
    V, F = np.asarray(ball.vertices), np.asarray(ball.faces, np.int64)
    start = V[:, 2] > 0
    field = HighlightField(FieldMLP(8, 1), Normalizer.fit(V, "z"), click_start=start)
    HighlightedMesh(V, F, np.full(len(V), 0.5, np.float32), field).save(tmp_path / "same.ply")
    assert np.array_equal(HighlightField.load(tmp_path / "same.field").click_start, start)
    finer = ball.subdivide()
    HighlightedMesh(np.asarray(finer.vertices), np.asarray(finer.faces, np.int64),
                    np.full(len(finer.vertices), 0.5, np.float32), field).save(tmp_path / "finer.ply")
    assert HighlightField.load(tmp_path / "finer.field").click_start is None
    assert field.click_start is start  # the field in memory is left as it was


def test_config_round_trip_and_validation():
    config = preset("paper", object="dog", region="hat")
    config.views.primary_view = (0.5, 0.1)
    config.optim.field_budget = None
    again = config_from_dict(json.loads(json.dumps(config_to_dict(config))))
    assert again == config
    assert again.prompt == "A 3D render of a gray dog with highlighted hat"
    # the paper's defaults
    assert (config.optim.iterations, config.optim.lr, config.views.n_views, config.render.resolution) == (2500, 1e-4, 5, 224)
    assert (config.field.width, config.field.depth) == (256, 4)
    with pytest.raises(InputError, match="unknown setting"):
        config_from_dict({"optim": {"iterationz": 3}})
    with pytest.raises(InputError, match="integer"):
        config_from_dict({"optim": {"iterations": "many"}})
    bad = preset("paper", object="dog", region="hat")
    bad.optim.lr = -1
    with pytest.raises(InputError, match="learning rate"):
        bad.validate()


def test_paper_mlp_has_six_linear_layers():
    mlp = FieldMLP()
    assert sum(isinstance(m, torch.nn.Linear) for m in mlp.modules()) == 6
    out = mlp(torch.rand(7, 3))
    assert out.shape == (7,) and torch.all((out > 0) & (out < 1))
