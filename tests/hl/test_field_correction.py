"""The surface correction of a refined field: offsets at vertices, linear between, queryable anywhere."""

import json

import numpy as np
import pytest
import torch
import trimesh

from hl.errors import InputError
from hl.field import FieldMLP, HighlightField
from hl.field_correction import SurfaceCorrection
from hl.normalize import Normalizer


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=3)  # 642 vertices, the unit sphere: its own unit frame
    return np.asarray(m.vertices), np.asarray(m.faces, np.int64)


def test_no_offsets_no_correction(sphere):
    V, F = sphere
    assert SurfaceCorrection.from_vertex_offsets(V, F, np.zeros(len(V))) is None


def test_the_offsets_are_exact_at_the_vertices_and_zero_at_every_other_one(sphere):
    V, F = sphere
    offsets = np.zeros(len(V), np.float32)
    offsets[[0, 5, 17]] = [4.0, -7.5, 2.25]
    correction = SurfaceCorrection.from_vertex_offsets(V, F, offsets)
    assert len(correction.F) == int(np.isin(F, [0, 5, 17]).any(axis=1).sum())  # their triangles only
    np.testing.assert_allclose(correction.query(V), offsets, atol=1e-5)


def test_between_vertices_the_offset_is_linear_and_it_fades_off_the_surface(sphere):
    V, F = sphere
    a = 0
    b = int(next(v for v in F[np.any(F == a, axis=1)].ravel() if v != a))
    offsets = np.zeros(len(V), np.float32)
    offsets[a] = 6.0
    correction = SurfaceCorrection.from_vertex_offsets(V, F, offsets)
    middle = (V[a] + V[b]) / 2
    assert correction.query(middle[None])[0] == pytest.approx(3.0, abs=1e-4)  # halfway along the edge
    normal = V[a] / np.linalg.norm(V[a])
    near, far = V[a] + 0.4 * correction.tolerance * normal, V[a] + 1.01 * correction.tolerance * normal
    assert correction.query(near[None])[0] == pytest.approx(6.0, abs=1e-4)  # a remeshed copy's vertex
    assert correction.query(far[None])[0] == 0.0  # another surface close in space


def test_a_corrected_field_adds_the_offsets_to_the_log_odds_and_round_trips(sphere, tmp_path):
    V, F = sphere
    torch.manual_seed(0)
    V_mesh = V * 3 + [1, 2, 3]  # original coordinates; the field's frame maps them back to the unit sphere
    plain = HighlightField(FieldMLP(16, 1), Normalizer.fit(V_mesh, "y"), {"region": "cap"})
    offsets = np.zeros(len(V), np.float32)
    offsets[:40] = 5.0
    unit = plain.normalizer.to_unit(V_mesh)
    field = HighlightField(plain.mlp, plain.normalizer, plain.meta,
                           SurfaceCorrection.from_vertex_offsets(unit, F, offsets))
    p0, p = plain.query(V_mesh), field.query(V_mesh)
    z0 = np.log(p0 / (1 - p0))
    np.testing.assert_allclose(np.log(p / (1 - p)), z0 + offsets, atol=1e-3)
    field.save(tmp_path / "f")
    record = json.loads((tmp_path / "f" / "field.json").read_text())
    assert record["version"] == 2 and record["correction"]["vertices"] == len(field.correction.V)
    loaded = HighlightField.load(tmp_path / "f")
    np.testing.assert_array_equal(loaded.query(V_mesh), p)
    plain.save(tmp_path / "g")  # a field without one is written as before
    assert json.loads((tmp_path / "g" / "field.json").read_text())["version"] == 1
    assert HighlightField.load(tmp_path / "g").correction is None


def test_a_damaged_correction_is_refused(sphere, tmp_path):
    from safetensors.torch import load_file, save_file

    V, F = sphere
    offsets = np.zeros(len(V), np.float32)
    offsets[3] = 1.0
    HighlightField(FieldMLP(8, 1), Normalizer.fit(V, "y"), {},
                   SurfaceCorrection.from_vertex_offsets(V, F, offsets)).save(tmp_path)
    state = load_file(str(tmp_path / "field.safetensors"))
    state["correction.offsets"] = state["correction.offsets"][:-1]
    save_file(state, str(tmp_path / "field.safetensors"))
    with pytest.raises(InputError, match="invalid field correction"):
        HighlightField.load(tmp_path)
