"""The frame a field lives in: centre, scale and up axis.

A field is trained on positions mapped into the unit bounding sphere with
the chosen up axis turned to +y (the camera convention). The same
:class:`Normalizer` must be used to query the field anywhere else, which is
why it is saved with the field.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError

#: Rotation that takes each named up axis to +y (rows are the new x, y, z).
_UP_ROTATIONS = {
    "y": np.eye(3),
    "-y": np.diag([1.0, -1.0, -1.0]),
    "z": np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]),
    "-z": np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]),
    "x": np.array([[0, -1.0, 0], [1.0, 0, 0], [0, 0, 1.0]]),
    "-x": np.array([[0, 1.0, 0], [-1.0, 0, 0], [0, 0, 1.0]]),
}
UP_AXES = tuple(_UP_ROTATIONS)


@dataclass(frozen=True)
class Normalizer:
    """Maps original coordinates into the unit sphere, up axis to +y.

    ``unit = R @ (x - center) * scale``.

    Attributes
    ----------
    center : (3,) float64
        Centre of the bounding box, original coordinates.
    scale : float
        1 / (largest distance of a vertex from ``center``).
    up : str
        One of ``UP_AXES``; which original axis points up.
    """

    center: tuple[float, float, float]
    scale: float
    up: str = "y"

    @classmethod
    def fit(cls, V: np.ndarray, up: str = "y") -> "Normalizer":
        """Fit to vertices ``V`` (n, 3) float64."""
        if up not in _UP_ROTATIONS:
            raise InputError(f"unknown up axis '{up}' (choose from {', '.join(UP_AXES)})")
        center = (V.min(axis=0) + V.max(axis=0)) / 2
        radius = float(np.linalg.norm(V - center, axis=1).max())
        if radius == 0:
            raise InputError("mesh has zero extent")
        return cls(tuple(float(c) for c in center), 1.0 / radius, up)

    @property
    def rotation(self) -> np.ndarray:
        return _UP_ROTATIONS[self.up]

    def to_unit(self, X: np.ndarray) -> np.ndarray:
        """Original (N, 3) -> normalised (N, 3), float64."""
        return (np.asarray(X, dtype=np.float64) - np.asarray(self.center)) @ self.rotation.T * self.scale

    def from_unit(self, U: np.ndarray) -> np.ndarray:
        """Normalised (N, 3) -> original (N, 3), float64."""
        return np.asarray(U, dtype=np.float64) / self.scale @ self.rotation + np.asarray(self.center)

    def to_json(self) -> dict:
        return {"center": list(self.center), "scale": self.scale, "up": self.up}

    @classmethod
    def from_json(cls, data: dict) -> "Normalizer":
        try:
            center = tuple(float(c) for c in data["center"])
            scale = float(data["scale"])
            up = str(data["up"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"invalid normaliser record: {exc}") from None
        if len(center) != 3 or not np.all(np.isfinite(center)) or not (np.isfinite(scale) and scale > 0):
            raise InputError("invalid normaliser record: centre or scale out of range")
        if up not in _UP_ROTATIONS:
            raise InputError(f"invalid normaliser record: unknown up axis '{up}'")
        return cls(center, scale, up)
