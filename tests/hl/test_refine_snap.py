"""hl.refine.snap: the offsets that make what the clicks decide hold where the field cannot draw it."""

import numpy as np

from hl.refine.neighbourhood import ClickTargets
from hl.refine.snap import MARGIN, click_offsets


def targets(vertices, labels, decided, n=8):
    vertices = np.asarray(vertices, np.int64)
    decided = np.asarray(decided, bool)
    weights = np.where(decided, 1.0, 0.5).astype(np.float32)
    hold = np.ones(n, np.float32)
    hold[vertices] = 1 - weights
    return ClickTargets(vertices, np.asarray(labels, np.float32), weights, hold, decided, decided)


def test_only_decided_vertices_on_the_wrong_side_move_and_they_land_past_the_margin():
    z = np.array([-9.0, -0.2, 4.0, 0.5, -6.0, -6.0, 2.0, 3.0])
    # "in" on 0, 1, 2 (2 already in), "out" on 3; 4 and 5 "in" but reached without being decided; 6, 7 unreached
    t = targets([0, 1, 2, 3, 4, 5], [1, 1, 1, 0, 1, 1], [True, True, True, True, False, False])
    offsets = click_offsets(z, t, level=0.0)
    after = z + offsets
    np.testing.assert_allclose(after[[0, 1, 3]], [9.0, MARGIN, -MARGIN], atol=1e-5)  # as far past as it was
    # short of the threshold, and at least the margin
    assert np.all(offsets[[2, 4, 5, 6, 7]] == 0) and offsets.dtype == np.float32


def test_the_threshold_is_the_one_of_the_run():
    z = np.array([1.0, 1.0])
    level = np.log(0.8 / 0.2)  # threshold 0.8: z = 1 (p = 0.73) is out
    offsets = click_offsets(z, targets([0, 1], [1, 0], [True, True], n=2), level)
    assert z[0] + offsets[0] >= level + MARGIN - 1e-6 and offsets[1] == 0
