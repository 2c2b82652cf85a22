"""The neural style field: xyz -> (colour, displacement along the normal).

:class:`StyleMLP` is Text2Mesh's network (Michel et al., CVPR 2022), written
from the method's description: Gaussian random Fourier features of the
normalised position (sigma 5, 256 frequencies, the input kept), a shared
trunk of Linear + ReLU layers, then a colour branch and a displacement
branch of two Linear + ReLU layers each. The last layer of each branch
starts at zero, so the first render is the input mesh in gray 0.5 and
undisplaced::

    colour       = 0.5 + tanh(colour branch) / 2                  in [0, 1]
    displacement = max_displacement * tanh(displacement branch)   in the unit-sphere frame

:class:`StyleField` pairs the network with the :class:`~hl.normalize.Normalizer`
of the mesh it was trained on, answers in the original mesh's units, and
saves/loads as ``style_field.safetensors`` + ``style_field.json`` (never a
pickle), as :class:`hl.field.HighlightField` does for a highlight.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field as dc_field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..errors import InputError
from ..field import load_field_weights, read_field_record, write_field_files
from ..normalize import Normalizer

WEIGHTS_FILE = "style_field.safetensors"
META_FILE = "style_field.json"
FORMAT = "hl.style_field"
FORMAT_VERSION = 1


class FourierFeatures(nn.Module):
    """``[x, sin(2 pi x B), cos(2 pi x B)]`` with B (3, k) ~ N(0, sigma^2), fixed (a buffer, saved with the weights).

    Parameters
    ----------
    n_frequencies : int
        k, the number of random frequencies.
    sigma : float
        Standard deviation of the frequencies (cycles per unit of the normalised frame).
    """

    def __init__(self, n_frequencies: int = 256, sigma: float = 5.0):
        super().__init__()
        self.register_buffer("B", torch.randn(3, n_frequencies) * sigma)
        self.out_features = 3 + 2 * n_frequencies

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        angles = (2 * math.pi) * (x @ self.B)
        return torch.cat([x, torch.sin(angles), torch.cos(angles)], dim=1)


def _mlp(n_in: int, width: int, depth: int) -> list[nn.Module]:
    layers: list[nn.Module] = []
    for k in range(depth):
        layers += [nn.Linear(n_in if k == 0 else width, width), nn.ReLU()]
    return layers


class StyleMLP(nn.Module):
    """Fourier features -> trunk -> colour (3) and displacement (1) branches.

    With the defaults: features 3 + 2*256 = 515 wide, trunk 515 -> 256 and
    ``depth`` = 4 more Linear(256, 256) + ReLU, each branch 2 x (Linear(256,
    256) + ReLU) and a zero-initialised Linear(256, 3 or 1).

    Parameters
    ----------
    width, depth : int
        Trunk width and number of width->width trunk layers (after the first).
    branch_depth : int
        Linear + ReLU layers of each branch before its output layer.
    n_frequencies : int
    sigma : float
    max_displacement : float
        Largest displacement, in the unit-sphere frame (0.1: 10 % of the radius).
    """

    def __init__(self, width: int = 256, depth: int = 4, branch_depth: int = 2, n_frequencies: int = 256,
                 sigma: float = 5.0, max_displacement: float = 0.1):
        super().__init__()
        self.features = FourierFeatures(n_frequencies, sigma)
        self.trunk = nn.Sequential(*_mlp(self.features.out_features, width, depth + 1))
        self.color = nn.Sequential(*_mlp(width, width, branch_depth), nn.Linear(width, 3))
        self.displacement = nn.Sequential(*_mlp(width, width, branch_depth), nn.Linear(width, 1))
        for head in (self.color[-1], self.displacement[-1]):
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)
        self.width, self.depth, self.branch_depth = width, depth, branch_depth
        self.n_frequencies, self.sigma, self.max_displacement = n_frequencies, float(sigma), float(max_displacement)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (N, 3) float32 normalised positions -> colours (N, 3) in [0, 1], displacements (N,) (unit frame)."""
        h = self.trunk(self.features(x))
        color = 0.5 + 0.5 * torch.tanh(self.color(h))
        displacement = self.max_displacement * torch.tanh(self.displacement(h)[:, 0])
        return color, displacement

    def architecture(self) -> dict:
        """What :meth:`from_architecture` needs to rebuild this network (JSON-ready)."""
        return {"width": self.width, "depth": self.depth, "branch_depth": self.branch_depth,
                "n_frequencies": self.n_frequencies, "sigma": self.sigma, "max_displacement": self.max_displacement}

    @classmethod
    def from_architecture(cls, record: dict) -> "StyleMLP":
        """Rebuild from :meth:`architecture`'s record (ValueError when out of range)."""
        width, depth, branch = int(record["width"]), int(record["depth"]), int(record["branch_depth"])
        k, sigma, dmax = int(record["n_frequencies"]), float(record["sigma"]), float(record["max_displacement"])
        if not (1 <= width <= 8192 and 0 <= depth <= 64 and 0 <= branch <= 64 and 1 <= k <= 65536
                and math.isfinite(sigma) and sigma > 0 and math.isfinite(dmax) and 0 <= dmax <= 1):
            raise ValueError("architecture out of range")
        return cls(width, depth, branch, k, sigma, dmax)


@dataclass
class StyleField:
    """A trained style field, queryable at any point in the original mesh's frame.

    Attributes
    ----------
    mlp : StyleMLP
    normalizer : Normalizer
        The frame it was trained in (displacements are scaled back to mesh units with it).
    meta : dict
        ``prompt``, ``guidance``, ``clip``, ``iterations`` and anything else worth keeping (JSON-ready).

    Examples
    --------
    >>> field = StyleField.load("runs/shoe-cactus")             # doctest: +SKIP
    >>> colors, displacement = field.query(other_mesh.V)         # doctest: +SKIP
    """

    mlp: StyleMLP
    normalizer: Normalizer
    meta: dict = dc_field(default_factory=dict)

    @torch.no_grad()
    def query(self, points, batch_size: int = 65536) -> tuple[np.ndarray, np.ndarray]:
        """Colour and displacement at ``points``.

        Parameters
        ----------
        points : (N, 3) array_like of float
            Positions in the original mesh's coordinates.

        Returns
        -------
        colors : (N, 3) float32 in [0, 1]
        displacement : (N,) float32
            Along the surface normal, in the original mesh's units.
        """
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise InputError(f"query points must have shape (N, 3), got {points.shape}")
        colors, displacement = query_unit(self.mlp, self.normalizer.to_unit(points), batch_size)
        return colors, (displacement / self.normalizer.scale).astype(np.float32)

    def save(self, folder: str | os.PathLike) -> Path:
        """Write ``style_field.safetensors`` and ``style_field.json`` into ``folder`` (created if needed)."""
        record = {"format": FORMAT, "version": FORMAT_VERSION, "mlp": self.mlp.architecture(),
                  "normalizer": self.normalizer.to_json(), "meta": self.meta}
        return write_field_files(folder, self.mlp, record, WEIGHTS_FILE, META_FILE)

    @classmethod
    def load(cls, folder: str | os.PathLike, device: str | torch.device = "cpu") -> "StyleField":
        """Read a field saved by :meth:`save` (a stylize run directory, or any folder holding the two files)."""
        record, meta_path, weights_path = read_field_record(folder, WEIGHTS_FILE, META_FILE, "style field")
        try:
            if record.get("format") != FORMAT:
                raise ValueError(f"format is not {FORMAT}")
            mlp = StyleMLP.from_architecture(record["mlp"])
            normalizer = Normalizer.from_json(record["normalizer"])
            meta = dict(record.get("meta", {}))
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise InputError(f"{meta_path}: invalid style field description ({exc})") from None
        state = load_field_weights(mlp, weights_path, "style field")
        if not all(torch.isfinite(v).all() for v in state.values()):
            raise InputError(f"{weights_path}: invalid style field weights (NaN or infinite values)")
        return cls(mlp.to(device).eval(), normalizer, meta)


@torch.no_grad()
def query_unit(mlp: StyleMLP, unit_points: np.ndarray, batch_size: int = 65536) -> tuple[np.ndarray, np.ndarray]:
    """``mlp`` at normalised points (N, 3): colours (N, 3) float32 and displacements (N,) float32 (unit frame)."""
    device = next(mlp.parameters()).device
    x = torch.from_numpy(np.ascontiguousarray(unit_points, dtype=np.float32))
    was_training = mlp.training
    mlp.eval()
    colors, displacement = [], []
    for chunk in torch.split(x, batch_size):
        c, d = mlp(chunk.to(device))
        colors.append(c.cpu())
        displacement.append(d.cpu())
    mlp.train(was_training)
    if not colors:
        return np.zeros((0, 3), np.float32), np.zeros(0, np.float32)
    return torch.cat(colors).numpy().astype(np.float32), torch.cat(displacement).numpy().astype(np.float32)
