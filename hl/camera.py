"""Perspective cameras on a sphere around the origin, y up.

A view is an (azimuth, elevation) pair in radians: azimuth 0 looks from +z
towards the origin, positive elevation looks from above. Rays go through
pixel centres; row 0 is the top of the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking at the origin.

    Attributes
    ----------
    position : (3,) float64
    right, up, forward : (3,) float64
        Orthonormal camera frame (forward points at the origin).
    fov : float
        Vertical field of view, radians.
    """

    position: np.ndarray
    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    fov: float

    def ray_directions(self, resolution: int) -> np.ndarray:
        """Unit ray directions through pixel centres, (resolution**2, 3) float64, row-major."""
        t = math.tan(self.fov / 2)
        s = (np.arange(resolution) + 0.5) / resolution * 2 - 1
        x = s[None, :] * t
        y = -s[:, None] * t
        d = (self.forward[None, None] + x[..., None] * self.right[None, None]
             + y[..., None] * self.up[None, None])
        d = d.reshape(-1, 3)
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def project(self, X: np.ndarray, resolution: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (col, row as floats, pixel centres at .5) and depth of points X (N, 3)."""
        rel = X - self.position
        depth = rel @ self.forward
        t = math.tan(self.fov / 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (rel @ self.right) / (depth * t)
            y = (rel @ self.up) / (depth * t)
        col = (x + 1) / 2 * resolution
        row = (1 - y) / 2 * resolution
        return np.stack([col, row], axis=1), depth


def camera_from_view(azim: float, elev: float, radius: float = 2.0, fov: float = math.pi / 3) -> Camera:
    """Camera at ``radius`` from the origin at (azimuth, elevation), looking at the origin, y up."""
    position = radius * np.array([math.cos(elev) * math.sin(azim), math.sin(elev),
                                  math.cos(elev) * math.cos(azim)])
    forward = -position / np.linalg.norm(position)
    world_up = np.array([0.0, 1.0, 0.0])
    if math.cos(elev) < 0:  # past the pole the camera is upside down; keep the image continuous
        world_up = -world_up
    right = np.cross(forward, world_up)
    if np.linalg.norm(right) < 1e-8:  # looking straight down or up
        right = np.array([math.cos(azim), 0.0, -math.sin(azim)])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return Camera(position, right, up, forward, fov)


def sample_views(n: int, center: tuple[float, float], azim_std: float, elev_std: float,
                 generator: np.random.Generator) -> np.ndarray:
    """``n`` views (azimuth, elevation) ~ N(center, std) as (n, 2) float64 (the paper's sampling)."""
    azim = generator.normal(center[0], azim_std, size=n)
    elev = generator.normal(center[1], elev_std, size=n)
    return np.stack([azim, elev], axis=1)


def ring_views(n: int, elevation: float = 0.0) -> np.ndarray:
    """``n`` views evenly spaced in azimuth at one elevation, (n, 2) float64."""
    return np.stack([np.arange(n) * 2 * math.pi / n, np.full(n, elevation)], axis=1)
