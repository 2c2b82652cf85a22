"""The cameras of a run: its primary view and the views it sampled around it.

A run renders from ``views.bank_size`` views drawn once around the primary view (the view bank of
:class:`~hl.views.ViewBank`) and picks ``n_views`` of them each iteration. The bank's angles follow
from the saved config alone (``sample_views`` with the run's seed), so they are recomputed here
exactly; with ``bank_size`` 0 the run drew fresh views every iteration, and a sample of the same
distribution stands in for them.

Poses are in the run's normalised frame (unit sphere, up axis turned to +y), which is the frame the
viewer draws meshes in, and follow viser's camera convention (OpenCV: +z forward, +x right, +y down).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import camera_from_view, sample_views

#: Views drawn to picture the distribution of a run that had no view bank.
FRESH_SAMPLE = 64


@dataclass(frozen=True)
class CameraPose:
    """One camera for ``scene.add_camera_frustum``.

    Attributes
    ----------
    position : (3,) float64
    wxyz : (4,) float64
        Rotation camera -> world as a unit quaternion (OpenCV camera axes).
    fov : float
        Vertical field of view, radians.
    angles : (2,) float64
        (azimuth, elevation), radians.
    """

    position: np.ndarray
    wxyz: np.ndarray
    fov: float
    angles: np.ndarray


def camera_pose(azim: float, elev: float, radius: float, fov: float) -> CameraPose:
    """The pose of hl's camera at (azimuth, elevation) (see :func:`hl.camera.camera_from_view`)."""
    from viser.transforms import SO3

    camera = camera_from_view(azim, elev, radius, fov)
    rotation = np.stack([camera.right, -camera.up, camera.forward], axis=1)  # columns: camera x, y, z in world
    return CameraPose(camera.position, SO3.from_matrix(rotation).wxyz, fov, np.array([azim, elev]))


def run_cameras(config: dict) -> tuple[CameraPose | None, list[CameraPose], bool]:
    """(primary view, sampled views, whether those are the run's exact bank) from a run's config.json dict.

    The primary view is None when the run has not fixed one yet.
    """
    views, render, optim = config.get("views", {}), config.get("render", {}), config.get("optim", {})
    primary = views.get("primary_view")
    if primary is None:
        return None, [], False
    radius, fov = float(render.get("radius", 2.0)), float(render.get("fov", np.pi / 3))
    bank = int(views.get("bank_size", 0))
    exact = bank > 0
    # the same call as ViewBank makes, so the angles are the bank's own
    angles = sample_views(bank if exact else FRESH_SAMPLE, tuple(primary), float(views.get("azim_std", 0.0)),
                          float(views.get("elev_std", 0.0)), np.random.default_rng(int(optim.get("seed", 0))))
    sampled = [camera_pose(float(a), float(e), radius, fov) for a, e in angles]
    return camera_pose(float(primary[0]), float(primary[1]), radius, fov), sampled, exact
