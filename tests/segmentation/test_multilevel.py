"""Coarse-to-fine alpha-expansion: exact pieces, energy against plain alpha-expansion and gco, determinism."""

import numpy as np
import pytest

from segmentation.alpha_expansion import alpha_expansion, potts_energy
from segmentation.multilevel import (coarse_problem, grow_clusters, multilevel_expansion, restricted_expansion,
                                     unsettled_nodes)

from .conftest import random_problem


def hard_problem(subdivisions: int = 5, K: int = 5, seed: int = 0, lam: float = 0.02):
    """A Potts problem like hl-segment's on an icosphere, with weak, noisy maps (many near-ties).

    Every map is 0.5 +- 0.2 of a smooth random field plus per-vertex noise, the
    benchmark's hardest case (benchmarks/bench_graphcut.py, "weak").
    """
    import trimesh

    from segmentation import face_graph
    from segmentation.unary import data_costs, face_probabilities, normalize_rows

    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64)
    rng = np.random.default_rng(seed)
    smooth = np.cos(V @ rng.normal(scale=2.0, size=(3, 16)) + rng.uniform(0, 2 * np.pi, 16)) @ rng.normal(size=(16, K))
    P = np.clip(0.5 + 0.2 * np.tanh(smooth / smooth.std(0)) + 0.1 * rng.normal(size=smooth.shape), 0, 1)
    g = face_graph(V, F)
    unary = data_costs(normalize_rows(face_probabilities(F, P)), g.area)
    return unary, g.edges, lam * g.weight


@pytest.fixture(scope="module")
def hard():
    unary, edges, weights = hard_problem()
    return unary, edges, weights, alpha_expansion(unary, edges, weights)


# Force the coarse-to-fine path on a 20k-face graph: 20480 -> ~2560 -> ~320 nodes.
SMALL = dict(plain_below=0, coarsest=400)


def test_clusters_are_connected_and_cover_every_node(hard):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    unary, edges, weights, _ = hard
    cluster = grow_clusters(len(unary), edges, weights, ratio=8, seed=1)
    c = cluster.max() + 1
    assert cluster.min() == 0 and np.array_equal(np.unique(cluster), np.arange(c))
    assert 4 < len(unary) / c < 12                                       # about `ratio` nodes each
    inside = cluster[edges[:, 0]] == cluster[edges[:, 1]]
    kept = edges[inside]
    graph = coo_matrix((np.ones(len(kept)), (kept[:, 0], kept[:, 1])), shape=(len(unary), len(unary)))
    n_components, component = connected_components(graph, directed=False)
    assert n_components == c                                             # each cluster is one connected piece
    assert np.array_equal(np.unique(np.c_[cluster, component], axis=0)[:, 0], np.arange(c))


def test_coarse_energy_equals_fine_energy_of_clusterwise_labels(hard):
    unary, edges, weights, _ = hard
    cluster = grow_clusters(len(unary), edges, weights, ratio=8, seed=2)
    unary_c, edges_c, weights_c = coarse_problem(cluster, unary, edges, weights)
    assert np.all(edges_c[:, 0] < edges_c[:, 1]) and len(np.unique(edges_c, axis=0)) == len(edges_c)
    rng = np.random.default_rng(0)
    for _ in range(3):
        coarse = rng.integers(0, unary.shape[1], len(unary_c))
        assert potts_energy(coarse, unary_c, edges_c, weights_c) == pytest.approx(
            potts_energy(coarse[cluster], unary, edges, weights), rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_restricted_expansion_is_exact_on_its_nodes(seed):
    m, K = 12, 3
    unary, edges, weights = random_problem(m, K, seed)
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, K, m)
    free = rng.random(m) < 0.6
    out, _ = restricted_expansion(labels, free, unary, edges, weights)
    assert np.array_equal(out[~free], labels[~free])                     # the others keep their labels
    assert potts_energy(out, unary, edges, weights) <= potts_energy(labels, unary, edges, weights) + 1e-12
    # same answer as alpha-expansion on the whole graph with the other nodes pinned by huge data costs
    pinned = unary.copy()
    pinned[~free] += 1e6 * (np.arange(K)[None] != labels[~free, None])
    reference = alpha_expansion(pinned, edges, weights, init=labels)
    assert potts_energy(out, unary, edges, weights) == pytest.approx(
        potts_energy(reference.labels, unary, edges, weights), abs=1e-9)


def test_unsettled_nodes_are_the_boundary_and_the_unhappy(hard):
    unary, edges, weights, _ = hard
    incident = np.bincount(edges.ravel(), weights=np.r_[weights, weights], minlength=len(unary))
    labels = np.zeros(len(unary), dtype=np.int64)
    labels[:100] = 1
    out = unsettled_nodes(labels, unary, edges, incident)
    cut = labels[edges[:, 0]] != labels[edges[:, 1]]
    assert out[edges[cut].ravel()].all()
    # an interior node far from the boundary is unsettled exactly when another label pays even with all its edges cut
    interior = np.setdiff1d(np.arange(len(unary)), edges[cut].ravel())
    alone = np.delete(unary, 0, axis=1).min(axis=1) + incident < unary[:, 0]
    assert np.array_equal(out[interior], alone[interior])


def test_energy_close_to_plain_and_gco_on_a_hard_problem(hard):
    unary, edges, weights, plain = hard
    result = multilevel_expansion(unary, edges, weights, **SMALL)
    assert result.solver == "multilevel"
    assert result.energy_after == pytest.approx(potts_energy(result.labels, unary, edges, weights), rel=1e-12)
    assert result.energy_after <= 1.005 * plain.energy_after                     # the documented bound
    gco = pytest.importorskip("gco")
    labels = gco.cut_general_graph(edges.astype(np.int32), weights, unary, 1.0 - np.eye(unary.shape[1]),
                                   init_labels=np.argmin(unary, 1).astype(np.int32))
    assert result.energy_after <= 1.005 * potts_energy(np.asarray(labels), unary, edges, weights)


def test_same_seed_same_labels(hard):
    unary, edges, weights, _ = hard
    a = multilevel_expansion(unary, edges, weights, seed=3, **SMALL)
    b = multilevel_expansion(unary, edges, weights, seed=3, **SMALL)
    assert np.array_equal(a.labels, b.labels) and a.energy_after == b.energy_after
    # the seed is what varies the clusters
    assert not np.array_equal(grow_clusters(len(unary), edges, weights, 8, seed=3),
                              grow_clusters(len(unary), edges, weights, 8, seed=4))


def test_never_raises_the_energy_of_its_start(hard):
    unary, edges, weights, plain = hard
    for start in (np.argmin(unary, 1), plain.labels, np.zeros(len(unary), np.int64)):
        result = multilevel_expansion(unary, edges, weights, init=start, **SMALL)
        e_start = potts_energy(start, unary, edges, weights)
        assert result.energy_before == pytest.approx(e_start)
        assert result.energy_after <= e_start


def test_small_graphs_and_zero_smoothness_go_to_plain(hard):
    unary, edges, weights, plain = hard
    small = multilevel_expansion(unary, edges, weights)                  # 20480 <= PLAIN_BELOW nodes
    assert small.solver == "plain" and np.array_equal(small.labels, plain.labels)
    flat = multilevel_expansion(unary, edges, 0 * weights, plain_below=0)
    assert flat.solver == "plain" and np.array_equal(flat.labels, np.argmin(unary, 1))


def test_segment_solver_option(blobs, blob_maps):
    from hl.errors import InputError
    from segmentation import segment

    V, F = blobs
    auto = segment(V, F, blob_maps, smoothness=0.05)
    plain = segment(V, F, blob_maps, smoothness=0.05, solver="plain")
    assert auto.solver == plain.solver == "plain" and np.array_equal(auto.labels, plain.labels)
    multi = segment(V, F, blob_maps, smoothness=0.05, solver="multilevel")
    assert multi.solver == "multilevel" and multi.energy_after <= 1.005 * plain.energy_after
    assert set(multi.timings) == {"validation", "unary", "graph", "cut"}
    with pytest.raises(InputError, match="solver must be one of"):
        segment(V, F, blob_maps, solver="fast")


@pytest.mark.parametrize("solver", ["plain", "multilevel"])
def test_cli_solver_flag_is_used_and_recorded(tmp_path, blobs, blob_maps, solver, capsys):
    import json

    import trimesh

    from segmentation.cli import main

    V, F = blobs
    trimesh.Trimesh(V, F, process=False).export(tmp_path / "blobs.obj")
    files = []
    for k in range(blob_maps.shape[1]):
        files.append(str(tmp_path / f"class{k}.npy"))
        np.save(files[-1], blob_maps[:, k])
    out = tmp_path / "seg"
    assert main([str(tmp_path / "blobs.obj"), "--probabilities", *files, "-o", str(out), "--solver", solver,
                 "--no-render"]) == 0
    assert json.loads((out / "labels.json").read_text())["graph_cut"]["solver"] == solver
    assert f", {solver})" in capsys.readouterr().out
    assert main([str(tmp_path / "blobs.obj"), "--probabilities", *files, "-o", str(tmp_path / "x"),
                 "--solver", "fast"]) == 2
