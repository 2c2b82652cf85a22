"""delete and select: exactly which faces survive, and p rides with its vertex."""

import numpy as np
import pytest

from edits import delete, select
from hl.errors import InputError


def _original_index(out_V, V):
    """Index into V of each output vertex (matched by exact position)."""
    lookup = {tuple(v): i for i, v in enumerate(V)}
    return np.array([lookup[tuple(v)] for v in out_V])


def _face_set(F):
    return {tuple(sorted(f)) for f in F.tolist()}


@pytest.mark.parametrize("threshold", [0.5, 0.8])
def test_delete(hm_soft, threshold):
    hm = hm_soft
    region = hm.p >= threshold
    out = delete(hm, threshold=threshold)
    idx = _original_index(out.V, hm.V)
    assert not region[idx].any(), "a region vertex survived"
    back = idx[out.F]  # output faces in input indices
    assert not region[back].any()
    expected = hm.F[~region[hm.F].any(axis=1)]
    assert _face_set(back) == _face_set(expected)
    assert len(out.F) == len(expected)
    np.testing.assert_array_equal(out.p, hm.p[idx])
    assert np.all(np.diff(idx) > 0), "vertex order must be kept"
    assert set(np.unique(out.F)) == set(range(len(out.V))), "unreferenced vertices must be dropped"


def test_delete_drops_vertices_left_without_faces():
    from hl.highlighted_mesh import HighlightedMesh

    # a fan: vertex 4 is not in the region but only touches faces that do
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 2, 0], [3, 0, 0]], float)
    F = np.array([[0, 1, 2], [1, 3, 2], [3, 4, 2], [1, 5, 3]])
    p = np.array([0, 0, 0, 1, 0, 0], np.float32)
    out = delete(HighlightedMesh(V, F, p))
    np.testing.assert_array_equal(out.F, [[0, 1, 2]])
    np.testing.assert_array_equal(out.V, V[:3])


@pytest.mark.parametrize("threshold", [0.5, 0.3])
def test_select(hm_soft, threshold):
    hm = hm_soft
    region = hm.p >= threshold
    out = select(hm, threshold=threshold)
    idx = _original_index(out.V, hm.V)
    assert region[idx].all()
    expected = hm.F[region[hm.F].all(axis=1)]
    assert _face_set(idx[out.F]) == _face_set(expected)
    np.testing.assert_array_equal(idx[out.F], expected)  # same faces, same order, same corners
    np.testing.assert_array_equal(out.p, hm.p[idx])
    assert np.all(np.diff(idx) > 0)


def test_select_and_delete_partition_the_faces(hm_hard):
    # with a 0/1 region every face is either all-in, all-out or mixed; neither op keeps a mixed face
    hm = hm_hard
    inside = hm.mask[hm.F]
    n_mixed = int((inside.any(axis=1) & ~inside.all(axis=1)).sum())
    assert n_mixed > 0
    assert len(select(hm).F) + len(delete(hm).F) + n_mixed == len(hm.F)


def test_field_is_kept(hm_field):
    assert select(hm_field).field is hm_field.field
    assert delete(hm_field).field is hm_field.field


def test_nothing_left_is_an_input_error(hm_hard):
    from hl.highlighted_mesh import HighlightedMesh

    everything = HighlightedMesh(hm_hard.V, hm_hard.F, np.ones(len(hm_hard.V), np.float32))
    with pytest.raises(InputError, match="nothing would remain"):
        delete(everything)
    with pytest.raises(InputError, match="nothing would remain"):
        select(everything.replace(p=np.zeros(len(hm_hard.V), np.float32)))
