"""Resumable optimisation state in one safetensors file (nothing unpickled).

Tensors: the field's parameters, Adam's moments and step counts, the
sampling generator's state and the progress snapshots. Everything else
(iteration, history, Adam's hyper-parameters) is JSON in the file's
metadata, so the checkpoint is written with a single atomic rename.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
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
    snapshots : list of (int, (n,) float32 tensor)
        Field values at all vertices at some iterations, for the progress figure.
    """

    iteration: int
    history: list
    snapshots: list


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
    for i, (iteration, values) in enumerate(state.snapshots):
        tensors[f"snapshot.{i}"] = values.detach().cpu().contiguous()
    meta = {"iteration": state.iteration, "history": state.history,
            "snapshot_iterations": [it for it, _ in state.snapshots],
            "param_groups": opt["param_groups"]}
    path = Path(path)
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={"hl": json.dumps(meta)})
    return path


def load_checkpoint(path: str | os.PathLike, mlp: torch.nn.Module, optimizer: torch.optim.Optimizer,
                    generator: torch.Generator) -> TrainingState:
    """Restore ``mlp``, ``optimizer`` and ``generator`` in place; return the training state."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no checkpoint to resume from")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = json.loads(f.metadata()["hl"])
            tensors = {k: f.get_tensor(k) for k in f.keys()}
        device = next(mlp.parameters()).device
        mlp.load_state_dict({k[6:]: v.to(device) for k, v in tensors.items() if k.startswith("field.")})
        slots: dict[int, dict] = {}
        for key, value in tensors.items():
            if key.startswith("adam."):
                _, index, name = key.split(".", 2)
                slots.setdefault(int(index), {})[name] = value if name == "step" else value.to(device)
        optimizer.load_state_dict({"state": slots, "param_groups": meta["param_groups"]})
        generator.set_state(tensors["rng.sampling"])
        snapshots = [(int(it), tensors[f"snapshot.{i}"]) for i, it in enumerate(meta["snapshot_iterations"])]
        return TrainingState(int(meta["iteration"]), list(meta["history"]), snapshots)
    except InputError:
        raise
    except Exception as exc:  # a damaged or foreign file is the user's problem, not a bug
        raise InputError(f"{path}: checkpoint is damaged or not an hl checkpoint ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
