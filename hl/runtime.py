"""Where an optimisation runs: the torch device and the CPU thread count.

Shared by every optimisation (highlight, refine, stylize) and the benchmarks.
"""

from __future__ import annotations

import torch

from .errors import InputError


def resolve_device(name: str) -> torch.device:
    """'auto' -> CUDA when available, else CPU; validates explicit names."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise InputError(f"unknown device '{name}' (use auto, cpu, cuda or cuda:N)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"device '{name}' requested but CUDA is not available here")
    if device.type not in ("cpu", "cuda"):
        raise InputError(f"unsupported device '{name}' (use auto, cpu, cuda or cuda:N)")
    return device


def use_threads(threads: int) -> int:
    """Set torch's CPU thread count (0 = leave torch's default); return the count in use.

    Process-wide, like ``torch.set_num_threads``. The count is part of a run's
    config because CPU results are bit-identical only at the same thread count.
    """
    if threads and threads != torch.get_num_threads():
        torch.set_num_threads(threads)
    return torch.get_num_threads()
