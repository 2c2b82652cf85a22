"""The refinement's guard: its checks watch only where the field can flip, and the field kept is checked everywhere."""

import numpy as np
import pytest
import torch

from hl.field import FieldMLP
from hl.refine.neighbourhood import ClickTargets
from hl.refine.guard import Guard


def constant_field(z: float) -> FieldMLP:
    """A network whose log-odds are ``z`` everywhere."""
    mlp = FieldMLP(width=16, depth=1)
    with torch.no_grad():
        last = mlp.net[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([0.0, z]))
    return mlp


def one_click(n: int) -> ClickTargets:
    """An "in" click on vertex 0 that reaches nothing else."""
    hold = np.ones(n, np.float32)
    hold[0] = 0.0
    return ClickTargets(np.array([0]), np.array([1.0], np.float32), np.array([1.0], np.float32), hold,
                        np.array([True]), np.array([True]))


def points(far: int) -> np.ndarray:
    """Vertex 0 at the origin and ``far`` vertices well beyond the guard's risk distance from it."""
    rng = np.random.default_rng(0)
    direction = rng.normal(size=(far, 3))
    return np.concatenate([[[0.0, 0.0, 0.0]], 0.8 * direction / np.linalg.norm(direction, axis=1, keepdims=True)])


@pytest.mark.parametrize("far, kept", [(0, 10), (30, 0)])
def test_flips_beyond_the_watched_vertices_are_counted_once_the_field_kept_is_evaluated_everywhere(far, kept):
    V = points(far)
    source_p = np.full(len(V), 0.01)  # all out, and far from the threshold: nothing there is watched
    mlp = constant_field(-4.6)
    guard = Guard(mlp, V, source_p, one_click(len(V)), np.array([0]), np.array([True]), 0.5)
    assert guard.record()["watched_vertices"] == 1  # the clicked vertex only
    with torch.no_grad():  # the network now puts everything in: the click obeyed, and every far vertex flipped
        mlp.net[-1].bias.copy_(torch.tensor([0.0, 5.0]))
    guard.check(mlp, 10)
    assert guard.best_iteration == 10  # what the check sees: the click obeyed, nothing else flipped
    guard.restore(mlp)
    z, scores = guard.verify(mlp)
    record = guard.record()
    np.testing.assert_array_equal(z, (scores[:, 1] - scores[:, 0]).numpy())  # the scores of the network kept
    assert record["kept_iteration"] == kept
    assert record["checks"][-1]["whole field"] and record["checks"][-1]["collateral"] == far
    if kept:  # nothing flipped beyond the click: the obeying network stays
        assert np.all(z > 0)
    else:  # 30 flips beyond the reach against the click's 1: back to the source network
        assert np.allclose(z, -4.6, atol=1e-5)


def test_vertices_near_the_threshold_and_near_the_clicks_are_watched():
    V = np.concatenate([points(20), [[0.05, 0.0, 0.0]]])  # vertex 21: close in space to the click
    source_p = np.full(len(V), 0.01)
    source_p[5] = 0.3  # log-odds -0.85: within the watch margin of the threshold
    guard = Guard(constant_field(-4.6), V, source_p, one_click(len(V)), np.array([0]), np.array([True]), 0.5)
    assert guard.watched.tolist() == [0, 5, 21]


def a_click_reaching_two() -> tuple[np.ndarray, ClickTargets]:
    """Vertex 0 clicked "in", 30 far vertices, and vertices 31 and 32 beside the click, reached with weights 0.8, 0.4."""
    V = np.concatenate([points(30), [[0.02, 0.0, 0.0], [0.0, 0.02, 0.0]]])
    hold = np.ones(len(V), np.float32)
    hold[[0, 31, 32]] = [0.0, 0.2, 0.6]
    return V, ClickTargets(np.array([0, 31, 32]), np.ones(3, np.float32), np.array([1.0, 0.8, 0.4], np.float32),
                           hold, np.array([True, False, False]), np.array([True, False, False]))


def test_where_the_source_network_is_kept_its_moves_within_the_reach_are_kept_for_the_surface():
    V, targets = a_click_reaching_two()
    n = len(V)
    mlp = constant_field(-4.6)  # all out, far from the threshold: the 30 far vertices are not watched
    guard = Guard(mlp, V, np.full(n, 0.01), targets, np.array([0]), np.array([True]), 0.5)
    assert not guard.reached_moves().any()  # nothing checked yet
    with torch.no_grad():  # everything in: the click and what it reaches obeyed, and the 30 far vertices flipped
        mlp.net[-1].bias.copy_(torch.tensor([0.0, 5.0]))
    guard.check(mlp, 10)
    assert guard.best_iteration == 10 and not guard.reached_moves().any()  # that network is kept (for now)
    guard.restore(mlp)
    guard.verify(mlp)  # 30 flips beyond the reach against a gain of 2.2: back to the source network
    assert guard.best_iteration == 0
    assert guard.reached_moves().tolist() == [True, True, True]
    assert guard.record()["moves_kept_on_the_surface"] == 3


def test_the_moves_kept_on_the_surface_are_those_of_the_check_that_scored_best_not_the_one_that_moved_most():
    """Two checks, both worse than the source: the one that flipped less beyond the reach for what it moved wins."""
    V, targets = a_click_reaching_two()
    n = len(V)
    source_p = np.full(n, 0.3)  # the far vertices out, near the threshold: watched, so the checks see their flips
    source_p[[0, 31, 32]] = 0.01
    offsets = np.zeros(n, np.float32)  # with a constant network, what flips where: its log-odds plus these
    offsets[1:16], offsets[16:31], offsets[32] = -2.0, -3.2, -3.0
    mlp = constant_field(2.5)  # the click and vertex 31 in (gain 1.8), 15 far vertices flipped
    guard = Guard(mlp, V, source_p, targets, np.array([0]), np.array([True]), 0.5, offsets)
    guard.check(mlp, 10)
    with torch.no_grad():  # all three in (gain 2.2), and all 30 far vertices flipped
        mlp.net[-1].bias.copy_(torch.tensor([0.0, 3.5]))
    guard.check(mlp, 20)
    assert [(c["collateral"], c["gain"]) for c in guard.checks[1:]] == [(15, 1.8), (30, 2.2)]
    guard.restore(mlp)
    guard.verify(mlp)
    assert guard.best_iteration == 0  # both scored worse than the source: its network is kept
    assert guard.reached_moves().tolist() == [True, True, False]  # the first check's moves, not the second's
