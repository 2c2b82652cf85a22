"""The neural field: xyz -> probability of being in the region.

:class:`FieldMLP` is the paper's network (no positional encoding, softmax
over two classes). :class:`HighlightField` pairs it with the
:class:`~hl.normalize.Normalizer` of the mesh it was trained on and the
prompt, and saves/loads as ``field.safetensors`` + ``field.json`` (never a
pickle).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field as dc_field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .atomic import atomic_path, write_text_atomic
from .errors import InputError
from .normalize import Normalizer

WEIGHTS_FILE = "field.safetensors"
META_FILE = "field.json"
FORMAT_VERSION = 1


class FieldMLP(nn.Module):
    """3 -> width, ``depth`` x (Linear, ReLU, LayerNorm), -> 2-way softmax.

    With the paper's defaults (width 256, depth 4) that is 6 linear layers.

    Parameters
    ----------
    width : int
    depth : int
        Number of hidden width->width blocks.
    """

    def __init__(self, width: int = 256, depth: int = 4):
        super().__init__()
        # ReLU in place: its input (a Linear's output) is needed by nothing else, so no extra (N, width) buffer
        layers: list[nn.Module] = [nn.Linear(3, width), nn.ReLU(inplace=True), nn.LayerNorm(width)]
        for _ in range(depth):
            layers += [nn.Linear(width, width), nn.ReLU(inplace=True), nn.LayerNorm(width)]
        layers.append(nn.Linear(width, 2))
        self.net = nn.Sequential(*layers)
        self.width, self.depth = width, depth

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, 3) float32 normalised positions -> p (N,) float32, P(region)."""
        return torch.softmax(self.net(x), dim=-1)[:, 1]


@dataclass
class HighlightField:
    """A trained field, queryable at any point in the original mesh's frame.

    Attributes
    ----------
    mlp : FieldMLP
    normalizer : Normalizer
        The frame it was trained in.
    meta : dict
        ``object``, ``region``, ``prompt``, ``clip`` and anything else worth
        keeping (JSON-serialisable).
    """

    mlp: FieldMLP
    normalizer: Normalizer
    meta: dict = dc_field(default_factory=dict)

    @torch.no_grad()
    def query(self, points: np.ndarray, batch_size: int = 65536) -> np.ndarray:
        """Probability of the region at ``points``.

        Parameters
        ----------
        points : (N, 3) array_like of float
            Positions in the original mesh's coordinates.

        Returns
        -------
        (N,) float32 in [0, 1]
        """
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise InputError(f"query points must have shape (N, 3), got {points.shape}")
        unit = torch.from_numpy(self.normalizer.to_unit(points).astype(np.float32))
        device = next(self.mlp.parameters()).device
        was_training = self.mlp.training
        self.mlp.eval()
        out = [self.mlp(chunk.to(device)).cpu() for chunk in torch.split(unit, batch_size)]
        self.mlp.train(was_training)
        return torch.cat(out).numpy().astype(np.float32) if out else np.zeros(0, np.float32)

    def save(self, folder: str | os.PathLike) -> Path:
        """Write ``field.safetensors`` and ``field.json`` into ``folder`` (created if needed)."""
        record = {"format": "hl.field", "version": FORMAT_VERSION,
                  "mlp": {"width": self.mlp.width, "depth": self.mlp.depth},
                  "normalizer": self.normalizer.to_json(), "meta": self.meta}
        return write_field_files(folder, self.mlp, record, WEIGHTS_FILE, META_FILE)

    @classmethod
    def load(cls, folder: str | os.PathLike, device: str | torch.device = "cpu") -> "HighlightField":
        """Read a field saved by :meth:`save` (a run directory or a ``.field`` folder)."""
        record, meta_path, weights_path = read_field_record(folder, WEIGHTS_FILE, META_FILE, "field")
        try:
            width, depth = int(record["mlp"]["width"]), int(record["mlp"]["depth"])
            normalizer = Normalizer.from_json(record["normalizer"])
            meta = dict(record.get("meta", {}))
        except (ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{meta_path}: invalid field description ({exc})") from None
        if record.get("format") != "hl.field" or not (1 <= width <= 8192 and 0 <= depth <= 64):
            raise InputError(f"{meta_path}: not an hl field description")
        mlp = FieldMLP(width, depth)
        load_field_weights(mlp, weights_path, "field")
        return cls(mlp.to(device).eval(), normalizer, meta)


# -- the two files of a saved field (shared with hl.stylize's StyleField) ---------------------------

def write_field_files(folder: str | os.PathLike, mlp: torch.nn.Module, record: dict,
                      weights_file: str, meta_file: str) -> Path:
    """Write ``mlp``'s weights (safetensors) and ``record`` (JSON) into ``folder``, each atomically."""
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in mlp.state_dict().items()}
    with atomic_path(folder / weights_file) as tmp:
        save_file(state, str(tmp))
    write_text_atomic(folder / meta_file, json.dumps(record, indent=2))
    return folder


def read_field_record(folder: str | os.PathLike, weights_file: str, meta_file: str,
                      what: str) -> tuple[dict, Path, Path]:
    """The JSON description of a saved ``what`` in ``folder``, and the paths of its two files.

    Raises :class:`~hl.errors.InputError` when a file is missing or the JSON does not parse.
    """
    folder = Path(folder)
    meta_path, weights_path = folder / meta_file, folder / weights_file
    if not meta_path.is_file() or not weights_path.is_file():
        raise InputError(f"{folder}: no saved {what} here (expected {meta_file} and {weights_file})")
    try:
        record = json.loads(meta_path.read_text())
    except ValueError as exc:
        raise InputError(f"{meta_path}: invalid {what} description ({exc})") from None
    if not isinstance(record, dict):
        raise InputError(f"{meta_path}: invalid {what} description (not a JSON object)")
    return record, meta_path, weights_path


def load_field_weights(mlp: torch.nn.Module, weights_path: Path, what: str) -> dict:
    """Load safetensors weights into ``mlp``; returns the state dict. Refuses a file that does not fit."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        state = load_file(str(weights_path))
        mlp.load_state_dict(state)
    except (SafetensorError, RuntimeError, OSError) as exc:
        raise InputError(f"{weights_path}: invalid {what} weights ({str(exc).splitlines()[0]})") from None
    return state
