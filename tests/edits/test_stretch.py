import numpy as np
import pytest

from edits import stretch
from edits.region import bbox_diagonal
from hl.errors import InputError


def test_hard_shifts_exactly_the_region(hm_hard):
    hm = hm_hard
    out = stretch(hm, (0.1, -0.2, 0.05))
    shift = np.array([0.1, -0.2, 0.05]) * bbox_diagonal(hm.V)
    region = hm.p >= 0.5
    move = out.V - hm.V
    np.testing.assert_array_equal(move[~region], 0.0)
    np.testing.assert_allclose(move[region], np.broadcast_to(shift, move[region].shape), atol=1e-12)
    np.testing.assert_array_equal(out.F, hm.F)
    np.testing.assert_array_equal(out.p, hm.p)


def test_soft_shifts_by_p_times_offset_in_mesh_units(hm_soft):
    hm = hm_soft
    out = stretch(hm, [0, 0, 2.0], absolute=True, soft=True)
    np.testing.assert_allclose(out.V - hm.V, hm.p.astype(np.float64)[:, None] * [0, 0, 2.0], atol=1e-12)


def test_threshold(hm_soft):
    out = stretch(hm_soft, [1.0, 0, 0], absolute=True, threshold=0.8)
    moved = np.any(out.V != hm_soft.V, axis=1)
    np.testing.assert_array_equal(moved, hm_soft.p >= 0.8)


@pytest.mark.parametrize("offset", [(1, 2), (0, np.inf, 0), "abc"])
def test_bad_offset(hm_hard, offset):
    with pytest.raises((InputError, ValueError)):
        stretch(hm_hard, offset)


def test_field_dropped(hm_field):
    assert stretch(hm_field, (0, 0.1, 0)).field is None
