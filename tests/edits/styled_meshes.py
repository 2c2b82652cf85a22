"""Small styled meshes for the style/compose tests: a UV-mapped torus with texture seams, and textures."""

from __future__ import annotations

import numpy as np


def torus(n_major: int = 24, n_minor: int = 12, R: float = 1.0, r: float = 0.35):
    """A torus whose UV atlas has seams: V (n, 3), F (m, 3), uv (t, 2), uv_faces (m, 3).

    Vertices are shared around both circles (n = n_major * n_minor), texture
    coordinates are not: the (n_major + 1) x (n_minor + 1) UV grid repeats
    its first row and column, so the vertices on the two seams have two (one
    of them four) UVs. UVs fill [0.05, 0.95]^2, leaving a gutter.
    """
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    theta, phi = 2 * np.pi * i / n_major, 2 * np.pi * j / n_minor
    V = np.stack([(R + r * np.cos(phi)) * np.cos(theta), r * np.sin(phi),
                  (R + r * np.cos(phi)) * np.sin(theta)], axis=-1).reshape(-1, 3)
    ui, uj = np.meshgrid(np.arange(n_major + 1), np.arange(n_minor + 1), indexing="ij")
    uv = np.stack([0.05 + 0.9 * ui / n_major, 0.05 + 0.9 * uj / n_minor], axis=-1).reshape(-1, 2)

    def vid(a, b):
        return (a % n_major) * n_minor + (b % n_minor)

    def tid(a, b):
        return a * (n_minor + 1) + b

    a, b = i.ravel(), j.ravel()
    F = np.concatenate([np.stack([vid(a, b), vid(a + 1, b), vid(a + 1, b + 1)], 1),
                        np.stack([vid(a, b), vid(a + 1, b + 1), vid(a, b + 1)], 1)])
    T = np.concatenate([np.stack([tid(a, b), tid(a + 1, b), tid(a + 1, b + 1)], 1),
                        np.stack([tid(a, b), tid(a + 1, b + 1), tid(a, b + 1)], 1)])
    return V, F.astype(np.int64), uv, T.astype(np.int64)


def noise_texture(size: int, seed: int) -> np.ndarray:
    """(size, size, 3) uint8 random texels."""
    return np.random.default_rng(seed).integers(0, 256, (size, size, 3), dtype=np.uint8)
