"""Fixtures for the segmentation tests: a two-blob mesh with a concave crease, and class maps."""

from __future__ import annotations

import numpy as np
import pytest


def two_blobs(sections: int = 48, rings: int = 30):
    """Two unit spheres with centres at z = +-0.8, fused: a concave crease ring at z = 0.

    Returns
    -------
    V (n, 3) float64, F (m, 3) int64
        Watertight, outward normals; the crease is the ring of edges at z = 0.
    """
    import trimesh

    theta = np.linspace(0.0, np.pi - np.arccos(0.8), rings)
    top = np.c_[np.sin(theta), 0.8 + np.cos(theta)]
    bottom = np.c_[top[::-1, 0], -top[::-1, 1]][1:]
    mesh = trimesh.creation.revolve(np.r_[top, bottom][::-1], sections=sections)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


@pytest.fixture(scope="session")
def blobs():
    return two_blobs()


@pytest.fixture(scope="session")
def blob_maps(blobs):
    """Two noisy class maps whose soft boundary sits at z = 0.4, off the crease; 25% of values flipped."""
    V, _ = blobs
    rng = np.random.default_rng(0)
    upper = 1.0 / (1.0 + np.exp(-(V[:, 2] - 0.4) / 0.3))
    P = np.c_[upper, 1.0 - upper]
    flip = rng.random(P.shape) < 0.25
    P[flip] = 1.0 - P[flip]
    return P.astype(np.float32)


def random_problem(m: int, K: int, seed: int = 0, density: float = 0.4):
    """A random Potts problem on a random graph: unary (m, K), edges (e, 2), weights (e,)."""
    rng = np.random.default_rng(seed)
    pairs = np.array([(i, j) for i in range(m) for j in range(i + 1, m) if rng.random() < density], dtype=np.int64)
    pairs = pairs.reshape(-1, 2)
    return rng.random((m, K)), pairs, rng.random(len(pairs)) * 0.6
