"""Weights out of a TorchScript archive, without running anything in it.

The original OpenAI CLIP checkpoints are TorchScript archives. ``torch.jit.load``
would compile the archive's code and run it (a scripted ``__setstate__``
executes on load and can, for instance, create files), so hl never calls
it. :func:`read_torchscript_state_dict` instead reads ``data.pkl`` with a
restricted unpickler that can only rebuild tensors from the archive's
storages and fill inert placeholder objects, and takes the names of
parameters and buffers from the ``__parameters__``/``__buffers__`` lines
of the archive's code, read as text. The result equals what
``torch.jit.load(path).state_dict()`` gives.
"""

from __future__ import annotations

import collections
import os
import pickle
import re
import zipfile
from pathlib import Path

import torch

from .errors import InputError

_STORAGE_DTYPES = {
    "FloatStorage": torch.float32, "DoubleStorage": torch.float64, "HalfStorage": torch.float16,
    "BFloat16Storage": torch.bfloat16, "LongStorage": torch.int64, "IntStorage": torch.int32,
    "ShortStorage": torch.int16, "CharStorage": torch.int8, "ByteStorage": torch.uint8,
    "BoolStorage": torch.bool,
}
_CLASS = re.compile(r"^class (\w+)\(", re.M)
_NAMES = re.compile(r"^  __(parameters|buffers)__ = \[(.*?)\]", re.M | re.S)


class _ScriptObject:
    """Stands in for a scripted class instance: keeps the pickled state, runs nothing."""

    qualname = ("", "")

    def __setstate__(self, state):
        self.state = state


class _StorageType:
    def __init__(self, dtype: torch.dtype):
        self.dtype = dtype


def _identity_tag(value, *tag):
    return value


class _Unpickler(pickle.Unpickler):
    def __init__(self, data: bytes, archive: zipfile.ZipFile, prefix: str):
        import io

        super().__init__(io.BytesIO(data))
        self.archive, self.prefix = archive, prefix
        self.classes: dict[tuple[str, str], type] = {}

    def find_class(self, module: str, name: str):
        if module == "torch._utils" and name == "_rebuild_tensor_v2":
            return _rebuild_tensor
        if module == "torch._utils" and name == "_rebuild_parameter":
            return lambda data, requires_grad=False, hooks=None: data
        if module == "collections" and name == "OrderedDict":
            return collections.OrderedDict
        if module == "torch" and name in _STORAGE_DTYPES:
            return _StorageType(_STORAGE_DTYPES[name])
        if module == "torch.jit._pickle" and name == "restore_type_tag":
            return _identity_tag
        if module == "torch.jit._pickle" and name in ("build_intlist", "build_doublelist", "build_boollist",
                                                      "build_tensorlist"):
            return list
        if module.startswith("__torch__.") or module == "__torch__":
            key = (module, name)
            if key not in self.classes:
                self.classes[key] = type(name, (_ScriptObject,), {"qualname": key})
            return self.classes[key]
        raise pickle.UnpicklingError(f"refusing to load '{module}.{name}' (only tensors and module state are read)")

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage"):
            raise pickle.UnpicklingError(f"unexpected persistent id {pid!r}")
        _, kind, key, _location, numel = pid
        dtype = kind.dtype if isinstance(kind, _StorageType) else None
        if dtype is None or not isinstance(key, str) or not isinstance(numel, int) or numel < 0:
            raise pickle.UnpicklingError("damaged storage record")
        raw = self.archive.read(f"{self.prefix}/data/{key}")
        size = numel * torch.empty((), dtype=dtype).element_size()
        if len(raw) < size:
            raise pickle.UnpicklingError(f"storage {key} is truncated")
        if size == 0:
            return torch.empty(0, dtype=dtype)
        return torch.frombuffer(bytearray(raw[:size]), dtype=dtype)


def _rebuild_tensor(storage, offset, size, stride, requires_grad=False, hooks=None, metadata=None):
    if not isinstance(storage, torch.Tensor):
        raise pickle.UnpicklingError("tensor without storage")
    return storage.as_strided(tuple(size), tuple(stride), int(offset))


def _parameter_names(archive: zipfile.ZipFile, prefix: str) -> dict[tuple[str, str], tuple[list, list]]:
    """(module, class) -> (parameter names, buffer names), from the archive's code read as text."""
    table = {}
    code = f"{prefix}/code/"
    for name in archive.namelist():
        if not (name.startswith(code) and name.endswith(".py")):
            continue
        module = name[len(code):-3].replace("/", ".")
        text = archive.read(name).decode("utf-8", errors="replace")
        starts = [(m.start(), m.group(1)) for m in _CLASS.finditer(text)] + [(len(text), None)]
        for (start, cls), (end, _) in zip(starts, starts[1:]):
            lists = {"parameters": [], "buffers": []}
            for kind, body in _NAMES.findall(text[start:end]):
                lists[kind] = re.findall(r'"([^"]+)"', body)
            table[(module, cls)] = (lists["parameters"], lists["buffers"])
    return table


def _collect(obj, names, prefix: str, out: dict, depth: int = 0) -> None:
    if depth > 100:
        raise pickle.UnpicklingError("module nesting too deep")
    state = getattr(obj, "state", None)
    if not isinstance(state, dict):
        return
    params, buffers = names.get(obj.qualname, ([], []))
    for attribute, value in state.items():
        if isinstance(value, _ScriptObject):
            _collect(value, names, f"{prefix}{attribute}.", out, depth + 1)
        elif attribute in params or attribute in buffers:
            if isinstance(value, torch.Tensor):
                out[f"{prefix}{attribute}"] = value


def is_torchscript(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a TorchScript archive (a zip with a ``code/`` folder)."""
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        return any("/code/" in name or name.startswith("code/") for name in archive.namelist())


def read_torchscript_state_dict(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """The parameters and buffers of a TorchScript archive, by name, read without running it.

    Raises
    ------
    InputError
        Not a TorchScript archive, damaged, big-endian, or holding anything
        beyond tensors and module state (which is refused, not executed).
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            pickles = [n for n in archive.namelist() if n.endswith("/data.pkl") and n.count("/") == 1]
            if len(pickles) != 1:
                raise InputError(f"{path}: not a TorchScript archive (no data.pkl)")
            prefix = pickles[0].split("/", 1)[0]
            if f"{prefix}/byteorder" in archive.namelist() and archive.read(f"{prefix}/byteorder").strip() == b"big":
                raise InputError(f"{path}: big-endian TorchScript archives are not supported")
            unpickler = _Unpickler(archive.read(pickles[0]), archive, prefix)
            root = unpickler.load()
            names = _parameter_names(archive, prefix)
    except InputError:
        raise
    except Exception as exc:  # zip, pickle and tensor errors on a damaged or hostile file
        text = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{path}: unreadable TorchScript checkpoint ({text})") from None
    state: dict[str, torch.Tensor] = {}
    if isinstance(root, _ScriptObject):
        _collect(root, names, "", state)
    if not state:
        raise InputError(f"{path}: TorchScript archive holds no module weights hl can read")
    return state
