"""Resumable optimisation state in one safetensors file (nothing unpickled).

Tensors: the field's parameters, Adam's moments and step counts, the
sampling generator's state and the progress snapshots. Everything else
(iteration, history, Adam's hyper-parameters) is JSON in the file's
metadata, so the checkpoint is written with a single atomic rename.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import torch

from .atomic import atomic_path
from .errors import InputError

CHECKPOINT_FILE = "checkpoint.safetensors"


@dataclass
class TrainingState:
    """Everything needed to continue an optimisation exactly.

    Attributes
    ----------
    iteration : int
        Iterations completed.
    history : list of dict
        One record per completed iteration (``iteration``, ``loss``, ``similarity``, ``seconds``).
    snapshots : list of (int, (n,) or (n, c) float32 tensor)
        Field values at all vertices at some iterations, for the progress figure
        (a highlight keeps p (n,), a stylization colour and displacement (n, 4)).
    extra : dict of str -> tensor
        Any other state the caller needs to continue exactly (a stylization keeps the
        displacement its ray-casting scene was built from).
    """

    iteration: int
    history: list
    snapshots: list
    extra: dict = field(default_factory=dict)


def save_checkpoint(path: str | os.PathLike, mlp: torch.nn.Module, optimizer: torch.optim.Optimizer,
                    generator: torch.Generator, state: TrainingState) -> Path:
    """Write the checkpoint atomically to ``path``."""
    from safetensors.torch import save_file

    tensors = {f"field.{k}": v.detach().cpu().contiguous() for k, v in mlp.state_dict().items()}
    opt = optimizer.state_dict()
    for index, slots in opt["state"].items():
        for name, value in slots.items():
            value = value if isinstance(value, torch.Tensor) else torch.tensor(value)
            tensors[f"adam.{index}.{name}"] = value.detach().cpu().contiguous()
    tensors["rng.sampling"] = generator.get_state().contiguous()
    tensors["rng.torch"] = torch.get_rng_state().contiguous()  # unused by the loop today; cheap insurance
    for i, (iteration, values) in enumerate(state.snapshots):
        tensors[f"snapshot.{i}"] = values.detach().cpu().contiguous()
    for name, value in state.extra.items():
        tensors[f"extra.{name}"] = value.detach().cpu().contiguous()
    meta = {"iteration": state.iteration, "history": state.history,
            "snapshot_iterations": [it for it, _ in state.snapshots],
            "param_groups": opt["param_groups"]}
    path = Path(path)
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={"hl": json.dumps(meta)})
    return path


HISTORY_KEYS = ("iteration", "loss", "similarity", "seconds")


def _check_meta(meta, n_groups: int) -> None:
    """Types and ranges of the JSON part, before any of it is used."""
    def number(x):
        return isinstance(x, (int, float)) and not isinstance(x, bool)

    if not isinstance(meta, dict):
        raise ValueError("metadata is not a JSON object")
    iteration = meta.get("iteration")
    if not isinstance(iteration, int) or isinstance(iteration, bool) or iteration < 0:
        raise ValueError("'iteration' must be an integer >= 0")
    history = meta.get("history")
    if not isinstance(history, list) or len(history) > iteration or not all(
            isinstance(h, dict) and set(h) == set(HISTORY_KEYS) and all(number(h[k]) for k in HISTORY_KEYS)
            for h in history):
        raise ValueError(f"'history' must be a list of at most {iteration} records with {', '.join(HISTORY_KEYS)}")
    snaps = meta.get("snapshot_iterations")
    if not isinstance(snaps, list) or not all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i <= iteration
                                              for i in snaps):
        raise ValueError("'snapshot_iterations' must be a list of iterations")
    groups = meta.get("param_groups")
    if not isinstance(groups, list) or len(groups) != n_groups or not all(isinstance(g, dict) for g in groups):
        raise ValueError(f"'param_groups' must list {n_groups} optimiser parameter groups")


def read_checkpoint_meta(path: str | os.PathLike) -> dict:
    """The checkpoint's JSON metadata (iteration, history, ...), checked, without loading any tensor.

    Lets ``--resume`` reject a missing, damaged or foreign checkpoint before
    the CLIP model and the view bank are built.
    """
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no checkpoint to resume from")
    try:
        with safe_open(str(path), framework="pt") as f:
            raw = (f.metadata() or {}).get("hl")
            keys = set(f.keys())
        if raw is None:
            raise ValueError("no hl metadata")
        meta = json.loads(raw)
        groups = meta.get("param_groups") if isinstance(meta, dict) else None
        _check_meta(meta, len(groups) if isinstance(groups, list) else -1)
        if "rng.sampling" not in keys or not any(k.startswith("field.") for k in keys):
            raise ValueError("no field weights or sampling state")
        return meta
    except Exception as exc:
        text = str(exc).strip()
        raise InputError(f"{path}: checkpoint is damaged or not an hl checkpoint ({type(exc).__name__}"
                         f"{': ' + text.splitlines()[0][:200] if text else ''})") from None


def load_checkpoint(path: str | os.PathLike, mlp: torch.nn.Module, optimizer: torch.optim.Optimizer,
                    generator: torch.Generator, n_vertices: int | None = None,
                    snapshot_shape: tuple[int, ...] = (), extra: dict | None = None) -> TrainingState:
    """Restore ``mlp``, ``optimizer`` and ``generator`` in place; return the training state.

    The file is read with safetensors (no pickle). Its JSON metadata is
    checked for types and ranges, every tensor for the shape the model and
    the optimiser expect (snapshots: ``n_vertices`` rows, when given, of
    ``snapshot_shape`` each: () for one value per vertex, (4,) for four;
    ``extra``: name -> the shape each extra tensor must have);
    the optimiser's hyper-parameters are the ones it was built with (from
    the validated run configuration), not the file's. Torch's global RNG is
    restored too when the file has it.

    Raises
    ------
    InputError
        Missing, damaged or foreign checkpoint, or one made for another
        field architecture.
    """
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no checkpoint to resume from")
    try:
        with safe_open(str(path), framework="pt") as f:
            raw = (f.metadata() or {}).get("hl")
            if raw is None:
                raise ValueError("no hl metadata")
            meta = json.loads(raw)
            _check_meta(meta, len(optimizer.param_groups))
            tensors = {k: f.get_tensor(k) for k in f.keys()}
        device = next(mlp.parameters()).device
        expected = mlp.state_dict()
        field = {k[6:]: v for k, v in tensors.items() if k.startswith("field.")}
        if set(field) != set(expected):
            raise ValueError("its field has other layers than this run's")
        for name, value in field.items():
            if value.shape != expected[name].shape or not value.is_floating_point():
                raise ValueError(f"field.{name} has shape {tuple(value.shape)}, expected {tuple(expected[name].shape)}")
            if not torch.isfinite(value).all():
                raise ValueError(f"field.{name} holds NaN or infinite values")
        params = [p for group in optimizer.param_groups for p in group["params"]]
        slots: dict[int, dict] = {}
        for key, value in tensors.items():
            if key.startswith("adam."):
                _, index, name = key.split(".", 2)
                if not index.isdigit() or int(index) >= len(params) or name not in ("step", "exp_avg", "exp_avg_sq"):
                    raise ValueError(f"unexpected optimiser entry {key}")
                shape = () if name == "step" else params[int(index)].shape
                if value.shape != shape or not value.is_floating_point():
                    raise ValueError(f"{key} has shape {tuple(value.shape)}, expected {tuple(shape)}")
                slots.setdefault(int(index), {})[name] = value if name == "step" else value.to(device)
        if any(len(s) != 3 for s in slots.values()):
            raise ValueError("incomplete optimiser state")
        snapshots = []
        for i, it in enumerate(meta["snapshot_iterations"]):
            values = tensors[f"snapshot.{i}"]
            if values.ndim != 1 + len(snapshot_shape) or tuple(values.shape[1:]) != tuple(snapshot_shape) or \
                    not values.is_floating_point() or (n_vertices is not None and len(values) != n_vertices):
                raise ValueError(f"snapshot.{i} is not a vector of probabilities" if not snapshot_shape else
                                 f"snapshot.{i} does not hold {snapshot_shape} values per vertex")
            snapshots.append((int(it), values))
        extras = {}
        for name, shape in (extra or {}).items():
            value = tensors.get(f"extra.{name}")
            if value is None or tuple(value.shape) != tuple(shape) or not value.is_floating_point() or \
                    not torch.isfinite(value).all():
                raise ValueError(f"extra.{name} is missing or not {tuple(shape)} finite values")
            extras[name] = value
        mlp.load_state_dict({k: v.to(device) for k, v in field.items()})
        groups = optimizer.state_dict()["param_groups"]
        optimizer.load_state_dict({"state": slots, "param_groups": groups})
        generator.set_state(tensors["rng.sampling"])
        if "rng.torch" in tensors:
            torch.set_rng_state(tensors["rng.torch"])
        return TrainingState(int(meta["iteration"]), list(meta["history"]), snapshots, extras)
    except InputError:
        raise
    except Exception as exc:  # a damaged or foreign file is the user's problem, not a bug
        text = str(exc).strip()
        raise InputError(f"{path}: checkpoint is damaged or not an hl checkpoint ({type(exc).__name__}"
                         f"{': ' + text.splitlines()[0][:200] if text else ''})") from None
