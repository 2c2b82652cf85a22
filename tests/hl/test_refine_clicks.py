"""hl.refine's pure parts: checking clicks, snapping points, merging, and where a click acts."""

import numpy as np
import pytest
import trimesh

from hl.errors import InputError
from hl.refine.clicks import check_vertex_ids, merge_clicks, snap_to_vertices
from hl.refine.neighbourhood import click_targets


def two_spheres(gap=0.05):
    """Two icospheres (642 vertices each) whose surfaces are ``gap`` apart in space."""
    a = trimesh.creation.icosphere(subdivisions=3)
    b = a.copy()
    b.apply_translation([2 + gap, 0, 0])
    both = trimesh.util.concatenate([a, b])
    return np.asarray(both.vertices), np.asarray(both.faces, dtype=np.int64)


def test_vertex_ids_are_checked_sorted_and_deduplicated():
    assert check_vertex_ids([5, 2, 5], 10).tolist() == [2, 5]
    assert check_vertex_ids(np.array([3.0]), 10).tolist() == [3]
    assert check_vertex_ids([], 10).dtype == np.int64
    with pytest.raises(InputError, match="vertex id 10 is out of range"):
        check_vertex_ids([1, 10], 10)
    with pytest.raises(InputError, match="out of range"):
        check_vertex_ids([-1], 10)
    with pytest.raises(InputError, match="integers"):
        check_vertex_ids([1.5], 10)
    with pytest.raises(InputError, match="integers"):
        check_vertex_ids([True], 10)


def test_points_snap_to_the_nearest_vertex():
    V, _ = two_spheres()
    ids = snap_to_vertices(V[[7, 900]] * 1.001, V)
    assert ids.tolist() == [7, 900]
    assert snap_to_vertices(V[3], V).tolist() == [3]  # one point as a flat triple
    with pytest.raises(InputError, match="off the mesh"):
        snap_to_vertices([[10.0, 10.0, 10.0]], V)
    with pytest.raises(InputError, match="finite"):
        snap_to_vertices([[np.nan, 0.0, 0.0]], V)
    with pytest.raises(InputError, match=r"\(k, 3\)"):
        snap_to_vertices([[1.0, 2.0]], V)


def test_new_clicks_override_earlier_opposite_ones():
    include, exclude = merge_clicks(np.array([4]), np.array([9]), {"include": [1, 9], "exclude": [2, 4]})
    assert include.tolist() == [1, 4] and exclude.tolist() == [2, 9]
    with pytest.raises(InputError, match="vertex 3 is marked both in"):
        merge_clicks(np.array([3]), np.array([3]))


def test_a_disk_follows_the_surface_not_space():
    V, F = two_spheres(gap=0.02)
    rightmost = int(np.argmax(np.where(np.arange(len(V)) < 642, V[:, 0], -np.inf)))  # facing the other sphere
    targets = click_targets(V, F, np.array([rightmost]), np.array([], np.int64), radius=0.1)
    assert rightmost in targets.vertices and len(targets.vertices) > 5
    assert np.all(targets.vertices < 642)  # never jumps the gap to the other sphere
    assert targets.weights[targets.vertices == rightmost] == 1 and np.all(targets.weights <= 1)
    assert np.all(targets.targets == 1)
    # the hold is released inside the disk and holds fully far away, including the other sphere
    assert np.all(targets.hold[targets.vertices] == 0) and np.all(targets.hold[642:] == 1)


def test_each_vertex_takes_the_label_of_its_nearest_click():
    V, F = two_spheres()
    top, bottom = int(np.argmax(V[:642, 1])), int(np.argmin(V[:642, 1]))
    targets = click_targets(V, F, np.array([top]), np.array([bottom]), radius=0.5)
    inside = targets.targets == 1
    assert np.all(V[targets.vertices[inside], 1] > -0.2) and np.all(V[targets.vertices[~inside], 1] < 0.2)


def test_radius_zero_constrains_the_clicks_only():
    V, F = two_spheres()
    targets = click_targets(V, F, np.array([1, 2]), np.array([3]), radius=0.0)
    assert sorted(targets.vertices.tolist()) == [1, 2, 3]
    assert targets.hold[[1, 2, 3]].tolist() == [0, 0, 0] and targets.hold.sum() == len(V) - 3
