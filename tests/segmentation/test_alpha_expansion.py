"""Alpha-expansion: each move is the optimal expansion, energy never rises, agrees with gco."""

import itertools

import numpy as np
import pytest

from segmentation.alpha_expansion import alpha_expansion, expansion_move, potts_energy

from .conftest import random_problem


@pytest.mark.parametrize("seed", range(6))
def test_each_move_is_the_best_expansion(seed):
    m, K = 9, 3
    unary, edges, weights = random_problem(m, K, seed)
    rng = np.random.default_rng(100 + seed)
    labels = rng.integers(0, K, m)
    for alpha in range(K):
        moved = expansion_move(labels, alpha, unary, edges, weights)
        assert np.all((moved == labels) | (moved == alpha))
        # brute force over every subset of nodes switching to alpha
        best = min(potts_energy(np.where(np.array(s, bool), alpha, labels), unary, edges, weights)
                   for s in itertools.product([0, 1], repeat=m))
        assert potts_energy(moved, unary, edges, weights) == pytest.approx(best, abs=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_energy_never_increases_and_is_within_factor_two(seed):
    m, K = 8, 3
    unary, edges, weights = random_problem(m, K, seed)
    seen = []
    result = alpha_expansion(unary, edges, weights, init=np.zeros(m, np.int64),
                             callback=lambda cycle, alpha, energy: seen.append(energy))
    energies = [result.energy_before] + seen
    assert all(b <= a + 1e-12 for a, b in zip(energies, energies[1:]))
    assert result.energy_after == pytest.approx(potts_energy(result.labels, unary, edges, weights))
    assert result.energy_after == energies[-1] and len(seen) == result.moves
    optimum = min(potts_energy(np.array(l), unary, edges, weights) for l in itertools.product(range(K), repeat=m))
    assert optimum - 1e-12 <= result.energy_after <= 2 * optimum + 1e-12  # Potts guarantee
    # converged: no single expansion improves it
    for alpha in range(K):
        moved = expansion_move(result.labels, alpha, unary, edges, weights)
        assert potts_energy(moved, unary, edges, weights) >= result.energy_after - 1e-9


def test_energy_never_increases_on_a_mesh(blobs, blob_maps):
    from segmentation import face_graph
    from segmentation.unary import data_costs, face_probabilities, normalize_rows

    V, F = blobs
    g = face_graph(V, F)
    Q = normalize_rows(face_probabilities(F, blob_maps))
    unary = data_costs(Q, g.area)
    seen = []
    result = alpha_expansion(unary, g.edges, 0.1 * g.weight, init=np.argmax(Q, 1),
                             callback=lambda c, a, e: seen.append(e))
    assert np.all(np.diff([result.energy_before] + seen) <= 1e-12)
    assert result.energy_after < 0.5 * result.energy_before
    assert result.cycles >= 1 and result.moves >= 2


def test_reordering_gives_the_same_labels(blobs, blob_maps):
    from segmentation import face_graph
    from segmentation.unary import data_costs, face_probabilities, normalize_rows

    V, F = blobs
    g = face_graph(V, F)
    Q = normalize_rows(face_probabilities(F, blob_maps))
    unary = data_costs(Q, g.area)
    plain = alpha_expansion(unary, g.edges, 0.05 * g.weight, reorder=False)
    ordered = alpha_expansion(unary, g.edges, 0.05 * g.weight, reorder=True)
    assert ordered.energy_after == pytest.approx(plain.energy_after, rel=1e-9)
    assert np.array_equal(ordered.labels, plain.labels)


def test_zero_weights_keep_the_argmin():
    unary, edges, weights = random_problem(30, 4, seed=3)
    result = alpha_expansion(unary, edges, np.zeros_like(weights))
    assert np.array_equal(result.labels, np.argmin(unary, 1))
    assert result.energy_after == result.energy_before


def test_bad_arguments():
    unary, edges, weights = random_problem(5, 2)
    with pytest.raises(ValueError):
        alpha_expansion(unary, edges, -weights - 1)
    with pytest.raises(ValueError):
        alpha_expansion(unary, edges, weights[:-1])
    with pytest.raises(ValueError):
        alpha_expansion(unary, edges, weights, init=np.full(5, 7))


def test_matches_gco_energy(blobs):
    gco = pytest.importorskip("gco", reason="gco-wrapper not installed (test-only extra)")
    from segmentation import face_graph
    from segmentation.unary import data_costs, face_probabilities, normalize_rows

    V, F = blobs
    rng = np.random.default_rng(5)
    centres = rng.normal(size=(5, 3))
    P = np.eye(5)[np.argmax(V @ centres.T, 1)] * 0.8 + 0.1
    flip = rng.random(P.shape) < 0.3
    P[flip] = 1 - P[flip]
    g = face_graph(V, F)
    Q = normalize_rows(face_probabilities(F, P))
    unary = data_costs(Q, g.area)
    for lam in (0.02, 0.1):
        w = lam * g.weight
        ours = alpha_expansion(unary, g.edges, w, init=np.argmax(Q, 1))
        theirs = gco.cut_general_graph(g.edges.astype(np.int32), w, unary, 1.0 - np.eye(5),
                                       init_labels=np.argmax(Q, 1).astype(np.int32))
        e_gco = potts_energy(theirs, unary, g.edges, w)
        assert abs(ours.energy_after - e_gco) <= 0.005 * e_gco
