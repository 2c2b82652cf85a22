"""Fixtures for the edits tests: small meshes with regions, and tiny fields."""

from __future__ import annotations

import numpy as np
import pytest
import torch


def make_field(V: np.ndarray, seed: int = 0, constant: float | None = None):
    """A small random HighlightField fitted to V's frame; ``constant`` makes it output that p everywhere."""
    from hl.field import FieldMLP, HighlightField
    from hl.normalize import Normalizer

    torch.manual_seed(seed)
    mlp = FieldMLP(width=16, depth=1)
    if constant is not None:
        last = mlp.net[-1]
        with torch.no_grad():
            last.weight.zero_()
            # softmax([0, b])[1] = constant  <=>  b = log(c / (1 - c))
            last.bias.copy_(torch.tensor([0.0, float(np.log(constant / (1 - constant)))]))
    field = HighlightField(mlp.eval(), Normalizer.fit(V), {"object": "test", "region": "part"})
    if constant is None:  # shift so that about half of V is in the region
        p = field.query(V).astype(np.float64).clip(1e-6, 1 - 1e-6)
        with torch.no_grad():
            mlp.net[-1].bias[1] -= float(np.median(np.log(p / (1 - p))))
    return field


def area_weighted_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Reference vertex normals: sum of incident face cross products (twice the area times the unit normal)."""
    cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for corner in range(3):
        np.add.at(N, F[:, corner], cross)
    return N / np.linalg.norm(N, axis=1, keepdims=True)


@pytest.fixture
def bumpy():
    """A bumpy, irregular closed mesh (perturbed icosphere): V (642, 3), F (1280, 3), vertices shuffled."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(1)
    V = np.asarray(m.vertices) * (1 + 0.15 * rng.random((len(m.vertices), 1)))
    V = V * np.array([1.0, 0.7, 1.3])
    perm = rng.permutation(len(V))
    inverse = np.argsort(perm)
    return V[perm], inverse[np.asarray(m.faces, dtype=np.int64)]


@pytest.fixture
def hm_hard(bumpy):
    """Region = the top (z > 0.4), p exactly 0 or 1."""
    from hl.highlighted_mesh import HighlightedMesh

    V, F = bumpy
    return HighlightedMesh(V, F, (V[:, 2] > 0.4).astype(np.float32))


@pytest.fixture
def hm_soft(bumpy):
    """A smooth p in [0, 1] rising along z, with values on both sides of 0.5."""
    from hl.highlighted_mesh import HighlightedMesh

    V, F = bumpy
    p = 1 / (1 + np.exp(-4 * V[:, 2]))
    return HighlightedMesh(V, F, p.astype(np.float32))


@pytest.fixture
def hm_field(bumpy):
    """p = the field's own values at the vertices, with the field attached."""
    from hl.highlighted_mesh import HighlightedMesh

    V, F = bumpy
    field = make_field(V, seed=3)
    return HighlightedMesh(V, F, field.query(V), field)
