"""hl.refine's pure parts: checking clicks, snapping points, merging, and where a click acts."""

import numpy as np
import pytest
import trimesh

from hl.errors import InputError
from hl.refine.clicks import check_vertex_ids, merge_clicks, snap_to_vertices
from hl.refine.neighbourhood import DEPTH_SLACK, FLAT, MIN_DEPTH, SPREAD, click_targets
from hl.refine.surface import CONVEX_SHARE, CREASE_WEIGHT, edge_graph, surface_graph
from scipy.sparse.csgraph import dijkstra


def two_spheres(gap=0.05, subdivisions=3):
    """Two icospheres (642 vertices each; 2562 with 4 subdivisions) whose surfaces are ``gap`` apart in space."""
    a = trimesh.creation.icosphere(subdivisions=subdivisions)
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


def spread_of(V, F, mask, include=(), exclude=(), reach=0.25, start=None):
    """Per vertex, the weight of the click term (0 where no click reaches) and its target."""
    targets = click_targets(surface_graph(V, F), np.array(include, np.int64), np.array(exclude, np.int64),
                            np.asarray(mask, bool), reach, start)
    weight, label = np.zeros(len(V)), np.full(len(V), -1.0)
    weight[targets.vertices], label[targets.vertices] = targets.weights, targets.targets
    reached = np.zeros(len(V), bool)
    reached[targets.vertices] = True
    assert np.all(targets.hold[reached] < 1) and np.all(targets.hold[~reached] == 1)  # reached: where the hold lets go
    return weight, label, targets


def test_a_click_follows_the_surface_not_space():
    V, F = two_spheres(gap=0.02)
    mask = np.ones(len(V), bool)  # both spheres highlighted: an "out" click is on the wrong side
    rightmost = int(np.argmax(np.where(np.arange(len(V)) < 642, V[:, 0], -np.inf)))  # facing the other sphere
    weight, label, targets = spread_of(V, F, mask, exclude=[rightmost])
    assert weight[rightmost] == 1 and (weight > 0).sum() > 5 and np.all(label[weight > 0] == 0)
    assert np.all(weight[642:] == 0)  # never jumps the gap to the other sphere
    # the hold is released where the click reaches and holds fully elsewhere, including the other sphere
    np.testing.assert_allclose(targets.hold, 1 - weight, atol=1e-6)
    assert np.all(targets.hold[642:] == 1)


def test_a_click_never_crosses_the_boundary_of_the_current_region():
    V, F = two_spheres()
    mask = V[:, 1] > 0.2  # a cap on each sphere
    inside = int(np.argmax(np.where(np.arange(len(V)) < 642, V[:, 1], -np.inf)))  # the first cap's top
    weight, label, _ = spread_of(V, F, mask, exclude=[inside])
    assert np.all(mask[weight > 0]) and np.all(label[weight > 0] == 0)
    outside = int(np.argmin(np.where(np.arange(len(V)) < 642, V[:, 1], np.inf)))  # the first sphere's bottom
    weight, label, _ = spread_of(V, F, mask, include=[outside])
    assert np.all(~mask[weight > 0]) and np.all(label[weight > 0] == 1) and (weight > 0).sum() > 20


def test_a_click_deep_in_a_wholly_wrong_region_clears_it_and_one_on_its_edge_only_a_shallow_band():
    V, F = two_spheres(subdivisions=4)  # fine enough that the ring next to the boundary is shallower than MIN_DEPTH
    first = np.arange(len(V)) < len(V) // 2
    mask = first & (V[:, 1] > 0.5)  # a cap of about 650 vertices, 0.5 deep at its top
    top = int(np.argmax(np.where(first, V[:, 1], -np.inf)))
    weight, _, _ = spread_of(V, F, mask, exclude=[top], reach=1.0)
    assert (weight[mask] > 0.5).mean() > 0.9
    depth = dijkstra(edge_graph(V, F), directed=False, indices=np.flatnonzero(first & ~mask), min_only=True)
    rim = np.flatnonzero(mask & (depth > 0))
    edge = int(rim[np.argmin(depth[rim])])  # a highlighted vertex next to the boundary
    weight, _, targets = spread_of(V, F, mask, exclude=[edge])
    assert targets.spreads[0]["wrong"] and targets.spreads[0]["depth"] == pytest.approx(MIN_DEPTH)
    deep = depth > DEPTH_SLACK * MIN_DEPTH * np.linalg.norm(V.max(axis=0) - V.min(axis=0))
    assert np.all(weight[deep] == 0) and (weight > 0).sum() > 1  # what lies deeper than the click is left alone


def test_a_click_the_prediction_already_agrees_with_pins_its_vertex_only():
    V, F = two_spheres()
    mask = V[:, 1] > 0.2
    agreeing = int(np.flatnonzero(mask)[0])
    weight, label, targets = spread_of(V, F, mask, include=[agreeing])
    assert np.flatnonzero(weight).tolist() == [agreeing] and not targets.spreads[0]["wrong"]


def test_a_spread_stops_before_an_opposite_click():
    V, F = two_spheres()
    first = np.arange(len(V)) < 642
    mask = first.copy()  # all of the first sphere highlighted
    top, bottom = int(np.argmax(np.where(first, V[:, 1], -np.inf))), int(np.argmin(np.where(first, V[:, 1], np.inf)))
    alone, _, _ = spread_of(V, F, mask, exclude=[top], reach=1.0)
    weight, label, _ = spread_of(V, F, mask, include=[bottom], exclude=[top], reach=1.0)
    assert alone[V[:, 1] < -0.2].max() > 0  # alone, the "out" click would reach the lower half
    assert label[bottom] == 1 and np.all(weight[(V[:, 1] < -0.1) & (label == 0)] == 0)


def test_two_opposite_clicks_on_neighbouring_vertices_each_spread_away_from_the_other():
    """A person clicking along a true edge puts an "in" and an "out" click side by side; neither may cancel the other."""
    V, F, x = folded_sheet(False)
    mask = x > 0.05  # the highlight's edge runs between the columns x = 0 and x = 0.1
    inside = int(np.argmin(np.abs(x - 0.1) + np.abs(V[:, 1])))  # "out": just inside the highlight
    outside = int(np.argmin(np.abs(x) + np.abs(V[:, 1])))  # "in": its neighbour just outside
    both, label, _ = spread_of(V, F, mask, include=[outside], exclude=[inside])
    for click, side, target, alone in ((outside, ~mask, 1, spread_of(V, F, mask, include=[outside])[0]),
                                       (inside, mask, 0, spread_of(V, F, mask, exclude=[inside])[0])):
        kept = both[side & (label == target)]
        assert (alone[side] > 0).sum() > 1 and label[click] == target
        assert kept.sum() >= 0.8 * alone[side].sum() and (kept > 0.5).sum() == (alone[side] > 0.5).sum()


def folded_sheet(fold: bool):
    """A 21 x 21 grid, flat, or folded 90 degrees along its middle column into a concave corner."""
    u, v = np.meshgrid(np.linspace(-1, 1, 21), np.linspace(-1, 1, 21))
    x, y = u.ravel(), v.ravel()
    V = np.stack([x, y, np.zeros_like(x)], axis=1)
    if fold:  # the half x > 0 turned up: a floor meeting a wall, normals facing each other
        V = np.stack([np.minimum(x, 0), y, np.maximum(x, 0)], axis=1)
    ids = np.arange(21 * 21).reshape(21, 21)
    a, b, c, d = ids[:-1, :-1].ravel(), ids[:-1, 1:].ravel(), ids[1:, :-1].ravel(), ids[1:, 1:].ravel()
    F = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.int64)
    return V, F, x


def test_creases_stop_a_spread():
    beyond = {}
    for fold in (False, True):
        V, F, x = folded_sheet(fold)
        near_fold = int(np.argmin(np.abs(x + 0.2) + np.abs(V[:, 1])))  # on the floor, 0.2 from the fold
        weight, _, _ = spread_of(V, F, np.ones(len(V), bool), exclude=[near_fold])
        beyond[fold] = weight[x > 0.1].max()
    assert beyond[False] > 0.5
    assert beyond[True] < 0.5 * beyond[False]  # the concave fold holds most of the spread back


def test_reach_zero_constrains_the_clicks_only():
    V, F = two_spheres()
    targets = click_targets(surface_graph(V, F), np.array([1, 2]), np.array([3]), np.zeros(len(V), bool), 0.0)
    assert sorted(targets.vertices.tolist()) == [1, 2, 3]
    assert targets.hold[[1, 2, 3]].tolist() == [0, 0, 0] and targets.hold.sum() == len(V) - 3


def test_creases_take_a_toll_on_their_vertices():
    V, F, x = folded_sheet(True)
    graph = surface_graph(V, F)
    on_fold = np.isclose(x[graph.edges[:, 0]], 0) & np.isclose(x[graph.edges[:, 1]], 0)
    bend = (90 - 5) / 90  # 90 degrees, concave, beyond the ordinary 5 of a mesh whose median edge is flat
    assert np.allclose(graph.bend[on_fold], bend) and np.allclose(graph.bend[~on_fold], 0.0, atol=1e-9)
    assert np.allclose(graph.strength, bend * np.isclose(x, 0))  # the fold's vertices, no others
    i, j = graph.edges[~on_fold & np.isclose(x[graph.edges[:, 1]], 0)][0]  # an edge from the floor onto the fold
    assert graph.costs[i, j] == pytest.approx(graph.lengths[i, j] * (1 + CREASE_WEIGHT * bend / 2))
    box = trimesh.creation.box().subdivide().subdivide()  # most edges flat, the cube's edges convex 90 degrees
    convex = surface_graph(np.asarray(box.vertices), np.asarray(box.faces, np.int64))
    assert np.allclose(np.unique(np.round(convex.bend, 9)), [0.0, CONVEX_SHARE * bend])


def flat_sheet(k=121):
    """A flat (k*k,) vertex sheet on [-1, 1]^2, 2/(k-1) between vertices, and its triangles."""
    u, v = np.meshgrid(np.linspace(-1, 1, k), np.linspace(-1, 1, k))
    V = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1)
    ids = np.arange(k * k).reshape(k, k)
    a, b, c, d = ids[:-1, :-1].ravel(), ids[:-1, 1:].ravel(), ids[1:, :-1].ravel(), ids[1:, 1:].ravel()
    F = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.int64)
    return V, F


def test_a_click_reaches_spread_times_its_depth_and_no_deeper_than_depth_slack_times_it():
    """On a flat sheet (no creases) the spread's extent is its two constants' times the click's depth."""
    V, F = flat_sheet()
    mask = V[:, 0] > 0.0  # the right half highlighted; an "out" click in it, 0.1 from its edge
    click = int(np.argmin(np.abs(V[:, 0] - 0.1) + np.abs(V[:, 1])))
    lengths = edge_graph(V, F)
    depth = dijkstra(lengths, directed=False, indices=np.flatnonzero(~mask), min_only=True)
    along = dijkstra(lengths, directed=False, indices=click)
    weight, _, targets = spread_of(V, F, mask, exclude=[click])
    diagonal = np.linalg.norm(V.max(axis=0) - V.min(axis=0))
    d = depth[click]
    record = targets.spreads[0]
    assert record["depth"] == pytest.approx(d / diagonal)
    assert record["reach"] == pytest.approx(SPREAD * d / diagonal)
    reached = weight > 0
    assert np.all(depth[reached] < DEPTH_SLACK * d + 1e-9) and np.all(along[reached] < SPREAD * d + 1e-9)
    # full weight no deeper than the click and within 1 - 1/FLAT of the reach; beyond, a fade, not a cut
    full = (depth <= d) & (along <= (1 - 1 / FLAT) * SPREAD * d * 0.95) & mask
    assert np.all(weight[full] == 1.0)
    assert ((weight > 0) & (weight < 1) & (depth > d) & (along < 0.5 * d)).any()


def test_a_click_decides_only_what_lies_no_deeper_than_itself():
    """Next to the boundary a click counts as MIN_DEPTH deep and reaches that far, but decides only its own depth."""
    V, F = flat_sheet()  # 1/60 between vertices: MIN_DEPTH is a few rings
    mask = V[:, 0] > 0.0
    depth = dijkstra(edge_graph(V, F), directed=False, indices=np.flatnonzero(~mask), min_only=True)
    edge = int(np.argmin(np.where(mask, np.abs(V[:, 0] - 1 / 60) + np.abs(V[:, 1]), np.inf)))  # one ring inside
    weight, _, targets = spread_of(V, F, mask, exclude=[edge])
    assert targets.spreads[0]["depth"] == pytest.approx(MIN_DEPTH)
    decided = np.zeros(len(V), bool)
    decided[targets.vertices[targets.decided]] = True
    assert decided[edge] and decided.sum() > 1 and np.all(depth[decided] <= depth[edge] + 1e-9)
    assert ((weight == 1) & (depth > depth[edge] + 1e-9)).any()  # full weight deeper than the click: the network's
    # a click deep inside decides everything its full weight reaches
    weight, _, targets = spread_of(V, F, mask, exclude=[int(np.argmin(np.abs(V[:, 0] - 0.5) + np.abs(V[:, 1])))])
    assert targets.spreads[0]["depth"] > MIN_DEPTH
    np.testing.assert_array_equal(targets.decided, targets.weights == 1)


def test_two_opposite_clicks_beside_the_start_fits_boundary_in_its_reverse_order_read_as_swapped_sides():
    """The fit drew the boundary right but had its sides swapped: each click of the pair spreads beyond its depth."""
    V, F = flat_sheet()  # 1/60 between vertices
    start = V[:, 0] > 0.0  # the fit: the right half; the truth: the left half
    at = lambda x, y=0.0: int(np.argmin(np.abs(V[:, 0] - x) + np.abs(V[:, 1] - y)))  # noqa: E731
    inside, outside, far_left = at(-1 / 60), at(1 / 60), at(-0.3)  # "in" left of the edge, "out" right of it

    def spread(mask, include, exclude, start):
        weight, label, targets = spread_of(V, F, mask, include, exclude, start=start)
        return weight, label, {s["vertex"]: s["swapped"] for s in targets.spreads}

    weight, label, swapped = spread(start, [inside], [outside], start)
    assert swapped == {inside: True, outside: True}
    assert weight[far_left] > 0 and label[far_left] == 1  # 0.3 deep in the left half: far beyond the depth limit
    right = weight[(V[:, 0] > 0.2) & (label == 0)]
    assert right.size > 0  # and the "out" click as far into the right half
    # without the start fit, or one click alone: no pair, the depth limit holds
    for args in (([inside], [outside], None), ([inside], [], start)):
        weight, _, swapped = spread(start, *args)
        assert not any(swapped.values()) and weight[far_left] == 0
    # an "in" click already obeyed (an earlier refinement put it in, with a strip) still spreads, through its strip
    after = V[:, 0] > -4 / 60
    weight, label, swapped = spread(after, [inside], [outside], start)
    assert swapped[inside] and weight[far_left] > 0 and label[far_left] == 1
    # both beside the fit's boundary on its outside, the "in" one farther out: the fit's edge ran a ring off the
    # true one, its sides swapped all the same (airplane model62, neighbouring-part start: clicks 1-2)
    weight, label, swapped = spread(start, [at(-2 / 60)], [at(-1 / 60)], start)
    assert swapped == {at(-2 / 60): True, at(-1 / 60): True} and weight[far_left] > 0 and label[far_left] == 1
    # both on its inside, the "out" one deeper in it: the same
    weight, label, swapped = spread(start, [at(1 / 60)], [at(2 / 60)], start)
    assert swapped == {at(1 / 60): True, at(2 / 60): True} and weight[far_left] > 0 and label[far_left] == 1
    # in the fit's order ("in" nearer its inside), an "out" click putting back what an earlier "in" click carried
    # too far corrects where the boundary runs, not its sides: no pair
    carried = V[:, 0] > -3 / 60
    weight, _, swapped = spread(carried, [at(-1 / 60)], [at(-2 / 60)], start)
    assert swapped == {at(-1 / 60): False, at(-2 / 60): False} and weight[far_left] == 0
    # nor a pair in the reverse order farther from the boundary than the floor (MIN_DEPTH: 3.4 rings here)
    weight, _, swapped = spread(start, [at(-5 / 60)], [at(-4 / 60)], start)
    assert not any(swapped.values())


def test_a_click_beside_an_opposite_one_counts_as_next_to_the_boundary_however_deep_it_lies():
    """An "in" click's spread claimed past the true edge; an "out" click beside it says the edge runs between them."""
    V, F = two_spheres(subdivisions=4)
    first = np.arange(len(V)) < len(V) // 2
    mask = first & (V[:, 1] > 0.3)  # a cap on the first sphere, as an earlier "in" click's spread left it
    top = int(np.argmax(np.where(first, V[:, 1], -np.inf)))
    ring = np.unique(F[np.any(F == top, axis=1)])
    beside = int(ring[ring != top][0])  # a neighbour of the top
    alone, _, targets = spread_of(V, F, mask, exclude=[beside])
    assert targets.spreads[0]["depth"] > 5 * MIN_DEPTH and (alone > 0).sum() > 500  # deep: clears most of the cap
    weight, label, targets = spread_of(V, F, mask, include=[top], exclude=[beside])
    out = next(s for s in targets.spreads if s["vertex"] == beside)
    assert out["wrong"] and out["depth"] == pytest.approx(MIN_DEPTH)
    assert sorted(np.flatnonzero(weight > 0).tolist()) == sorted([top, beside])  # the prediction's boundary is far
    assert label[top] == 1 and label[beside] == 0


def test_with_no_boundary_within_reach_an_opposite_click_beside_it_still_bounds_a_clicks_depth():
    V, F = two_spheres(subdivisions=4)
    mask = np.zeros(len(V), bool)  # an empty fit: an "in" click finds no boundary within reach
    beside = int(F[0][1])
    alone, _, targets = spread_of(V, F, mask, include=[F[0][0]])
    assert targets.spreads[0]["depth"] == pytest.approx(0.25) and targets.spreads[0]["reach"] == pytest.approx(0.25)
    weight, _, targets = spread_of(V, F, mask, include=[F[0][0]], exclude=[beside])
    spread = next(s for s in targets.spreads if s["label"] == "in")
    assert spread["depth"] == pytest.approx(MIN_DEPTH) and spread["reach"] == pytest.approx(SPREAD * MIN_DEPTH)
    assert 1 < (weight > 0).sum() < (alone > 0).sum() / 10
