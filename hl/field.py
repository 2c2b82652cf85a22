"""The neural field: xyz -> probability of being in the region.

:class:`FieldMLP` is the paper's network (no positional encoding, softmax
over two classes). :class:`HighlightField` pairs it with the
:class:`~hl.normalize.Normalizer` of the mesh it was trained on and the
prompt, and saves/loads as ``field.safetensors`` + ``field.json`` (never a
pickle). A refined field may also carry a
:class:`~hl.field_correction.SurfaceCorrection`: log-odds offsets on the
surface where clicks asked for a boundary finer than the network draws.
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
from .field_correction import PREFIX as CORRECTION_PREFIX, SurfaceCorrection
from .normalize import Normalizer

WEIGHTS_FILE = "field.safetensors"
META_FILE = "field.json"
FORMAT_VERSION = 1
#: The version written when the field carries a surface correction (older readers refuse it).
CORRECTED_VERSION = 2
#: ... and the prediction its clicks started from (older readers refuse it).
CLICKED_VERSION = 3
#: The safetensors key of that prediction (packed bits, one per vertex).
CLICK_START_KEY = "clicks.start"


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

    def log_odds(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, 3) float32 normalised positions -> ``log(p / (1 - p))`` (N,) float32.

        Read from the two class scores rather than from p, so that it stays exact where p is
        saturated (p = 1 - 1e-9 is still a finite log-odds).
        """
        scores = self.net(x)
        return scores[:, 1] - scores[:, 0]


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
    correction : SurfaceCorrection or None
        Log-odds added on the surface (what a refinement's clicks asked for
        finer than the network can draw), or None.
    click_start : (n,) bool or None
        In a refined field: per vertex of its mesh, the prediction (p >= the
        threshold) of the field the clicks started from, before the first
        refinement (:mod:`hl.refine.neighbourhood` reads which clicks correct
        that fit). None elsewhere.
    """

    mlp: FieldMLP
    normalizer: Normalizer
    meta: dict = dc_field(default_factory=dict)
    correction: SurfaceCorrection | None = None
    click_start: np.ndarray | None = None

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
        unit64 = self.normalizer.to_unit(points)
        scores = class_scores(self.mlp, torch.from_numpy(unit64.astype(np.float32)), batch_size)
        return self.from_scores(scores, unit64)

    @torch.no_grad()
    def from_scores(self, scores: torch.Tensor, unit_points: np.ndarray) -> np.ndarray:
        """What :meth:`query` returns at points where the network's class scores are already known.

        Parameters
        ----------
        scores : (N, 2) float32 tensor
            :func:`class_scores` of this field's network at ``unit_points``.
        unit_points : (N, 3) float64
            The points in the field's unit frame (``normalizer.to_unit``), for the correction.

        Returns
        -------
        (N,) float32 in [0, 1]
        """
        if len(scores) == 0:
            return np.zeros(0, np.float32)
        if self.correction is None:
            return torch.softmax(scores, dim=-1)[:, 1].numpy().astype(np.float32)
        # on the log-odds (the two class scores' difference), then back to p
        log_odds = scores[:, 1] - scores[:, 0]
        return torch.sigmoid(log_odds + torch.from_numpy(self.correction.query(unit_points))).numpy()

    def save(self, folder: str | os.PathLike) -> Path:
        """Write ``field.safetensors`` and ``field.json`` into ``folder`` (created if needed)."""
        version = CLICKED_VERSION if self.click_start is not None else \
            FORMAT_VERSION if self.correction is None else CORRECTED_VERSION
        record = {"format": "hl.field", "version": version,
                  "mlp": {"width": self.mlp.width, "depth": self.mlp.depth},
                  "normalizer": self.normalizer.to_json(), "meta": self.meta}
        extra = {}
        if self.correction is not None:
            record["correction"] = {"tolerance": self.correction.tolerance, "vertices": len(self.correction.V),
                                    "triangles": len(self.correction.F)}
            extra.update(self.correction.tensors())
        if self.click_start is not None:
            start = np.asarray(self.click_start, bool)
            record["click_start"] = {"vertices": len(start)}
            extra[CLICK_START_KEY] = torch.from_numpy(np.packbits(start))
        return write_field_files(folder, self.mlp, record, WEIGHTS_FILE, META_FILE, extra)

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
        state = load_field_weights(mlp, weights_path, "field", others=(CORRECTION_PREFIX, CLICK_START_KEY))
        correction = click_start = None
        if "correction" in record or any(key.startswith(CORRECTION_PREFIX) for key in state):
            try:
                correction = SurfaceCorrection.from_tensors(state, float(record["correction"]["tolerance"]))
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"{meta_path}: invalid field correction ({exc})") from None
        if "click_start" in record or CLICK_START_KEY in state:
            try:
                n = int(record["click_start"]["vertices"])
                bits = state[CLICK_START_KEY].numpy()
                if bits.dtype != np.uint8 or bits.shape != ((n + 7) // 8,):
                    raise ValueError(f"{bits.shape} {bits.dtype} bits for {n} vertices")
                click_start = np.unpackbits(bits, count=n).astype(bool)
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"{meta_path}: invalid clicks' start ({exc})") from None
        return cls(mlp.to(device).eval(), normalizer, meta, correction, click_start)


# -- the two files of a saved field (shared with hl.stylize's StyleField) ---------------------------

@torch.no_grad()
def class_scores(mlp: FieldMLP, unit_points: torch.Tensor, batch_size: int = 65536) -> torch.Tensor:
    """The network's two class scores (N, 2) float32, on the CPU, at ``unit_points`` (N, 3) float32.

    In chunks of ``batch_size`` points (the (chunk, width) activations bound the memory), in eval
    mode, on the network's device.
    """
    device = next(mlp.parameters()).device
    was_training = mlp.training
    mlp.eval()
    out = [mlp.net(chunk.to(device)).cpu() for chunk in torch.split(unit_points, batch_size)]
    mlp.train(was_training)
    return torch.cat(out) if out else torch.zeros((0, 2))


def write_field_files(folder: str | os.PathLike, mlp: torch.nn.Module, record: dict,
                      weights_file: str, meta_file: str, extra: dict | None = None) -> Path:
    """Write ``mlp``'s weights (safetensors, plus the tensors ``extra``) and ``record`` (JSON) into ``folder``,
    each atomically."""
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in mlp.state_dict().items()}
    state.update(extra or {})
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


def load_field_weights(mlp: torch.nn.Module, weights_path: Path, what: str,
                       others: str | tuple[str, ...] | None = None) -> dict:
    """Load safetensors weights into ``mlp``; returns the file's tensors. Refuses a file that does not fit.

    Tensors whose keys start with ``others`` (a prefix or a tuple of them) are not the network's: they are
    returned, not loaded.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        state = load_file(str(weights_path))
        mlp.load_state_dict({k: v for k, v in state.items() if others is None or not k.startswith(others)})
    except (SafetensorError, RuntimeError, OSError) as exc:
        raise InputError(f"{weights_path}: invalid {what} weights ({str(exc).splitlines()[0]})") from None
    return state
