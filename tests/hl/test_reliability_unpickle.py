"""Nothing from a file runs code.

Every file type hl reads (CLIP checkpoints in each accepted form, field
files, optimisation checkpoints, probability files) is fed a payload that
would create a file when unpickled or run; each is refused with exit 2 and
the file is never created. A static check keeps unsafe loaders out of the
code base.
"""

from __future__ import annotations

import os
import pickle
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from hl.cli import main as hl_main
from hl.errors import InputError

ROOT = Path(__file__).resolve().parents[2]


class Payload:
    """Unpickling this creates the file ``marker`` (what an attacker's code could do)."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.fixture
def marker(tmp_path):
    path = tmp_path / "PWNED"
    yield path
    assert not path.exists(), "a payload ran: the marker file was created"


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "ball.obj"
    trimesh.creation.icosphere(subdivisions=1).export(path)
    return path


def _expect_refused(code: int, err: str, *words: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err
    line = [ln for ln in err.splitlines() if ln.startswith(("hl: error: ", "hl-edit: error: "))]
    assert len(line) == 1, err
    for word in words:
        assert word in line[0], line[0]


def _highlight_with_clip(mesh_file, spec, out, capsys):
    capsys.readouterr()
    code = hl_main(["highlight", str(mesh_file), "--object", "ball", "--region", "top", "--clip", spec,
                    "-o", str(out / "run"), "--iterations", "1", "--no-progress", "--device", "cpu"])
    err = capsys.readouterr().err
    assert not (out / "run").exists()
    return code, err


def test_pickle_payload_really_would_run(tmp_path):
    """Sanity check of the payload itself: plain pickle.loads does create the file."""
    target = tmp_path / "created"
    pickle.loads(pickle.dumps(Payload(target)))
    assert target.exists()


@pytest.mark.parametrize("suffix", [".pt", ".bin", ".pth"])
def test_torch_save_payload_in_clip_checkpoint(mesh_file, tmp_path, marker, capsys, suffix):
    path = tmp_path / f"weights{suffix}"
    torch.save({"visual.proj": torch.zeros(2), "trap": Payload(marker)}, path)
    code, err = _highlight_with_clip(mesh_file, f"hl-tiny:{path}", tmp_path, capsys)
    _expect_refused(code, err, str(path), "nothing is unpickled")


@pytest.mark.parametrize("protocol", [0, 2, pickle.HIGHEST_PROTOCOL])
def test_raw_pickle_in_clip_checkpoint(mesh_file, tmp_path, marker, capsys, protocol):
    path = tmp_path / "weights.pt"
    path.write_bytes(pickle.dumps({"state_dict": Payload(marker)}, protocol=protocol))
    code, err = _highlight_with_clip(mesh_file, f"hl-tiny:{path}", tmp_path, capsys)
    _expect_refused(code, err, str(path))


def test_pickle_named_safetensors(mesh_file, tmp_path, marker, capsys):
    path = tmp_path / "weights.safetensors"
    path.write_bytes(pickle.dumps(Payload(marker)))
    code, err = _highlight_with_clip(mesh_file, f"hl-tiny:{path}", tmp_path, capsys)
    _expect_refused(code, err, str(path), "safetensors")


def _scripted_payload(marker: Path) -> torch.jit.ScriptModule:
    """A TorchScript module whose ``__setstate__`` creates ``marker`` when torch.jit.load runs it."""
    source = f'''
import torch
from typing import Tuple

class Trap(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.w = torch.zeros(2)

    def forward(self, x):
        return x + self.w

    @torch.jit.export
    def __getstate__(self) -> Tuple[torch.Tensor, bool]:
        return (self.w, self.training)

    @torch.jit.export
    def __setstate__(self, state: Tuple[torch.Tensor, bool]) -> None:
        self.training = state[1]
        self.w = state[0] + torch.from_file({str(marker)!r}, shared=True, size=2) * 0
'''
    module_file = marker.parent / "trap_module.py"
    module_file.write_text(source)
    import importlib.util

    spec = importlib.util.spec_from_file_location("trap_module", module_file)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return torch.jit.script(module.Trap())


def test_torchscript_payload_is_not_run(mesh_file, tmp_path, marker, capsys):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scripted = _scripted_payload(marker)
        path = tmp_path / "openai.pt"
        scripted.save(str(path))
        probe = tmp_path / "probe.pt"
        shutil.copy(path, probe)
        # the payload is real: torch.jit.load runs __setstate__ and creates the file
        torch.jit.load(str(probe))
    assert marker.exists()
    marker.unlink()
    code, err = _highlight_with_clip(mesh_file, f"hl-tiny:{path}", tmp_path, capsys)
    _expect_refused(code, err, str(path), "TorchScript")


def test_torchscript_weights_equal_jit_state_dict(tmp_path):
    """The no-execution reader gives exactly torch.jit.load(...).state_dict() on an honest archive."""
    import warnings

    from hl.clip_model import load_clip
    from hl.torchscript_weights import read_torchscript_state_dict

    visual = load_clip("hl-tiny:random").model.visual
    path = tmp_path / "visual.pt"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.jit.trace(visual, torch.rand(1, 3, 224, 224)).save(str(path))
        expected = torch.jit.load(str(path)).state_dict()
    got = read_torchscript_state_dict(path)
    assert sorted(got) == sorted(expected)
    for name, value in expected.items():
        assert torch.equal(got[name], value) and got[name].dtype == value.dtype, name


def test_torchscript_reader_refuses_foreign_globals(tmp_path, marker):
    """An archive whose data.pkl names anything but tensors and module classes is refused unread."""
    import zipfile

    from hl.torchscript_weights import read_torchscript_state_dict

    path = tmp_path / "forged.pt"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("forged/data.pkl", pickle.dumps(Payload(marker), protocol=2))
        z.writestr("forged/code/__torch__/m.py", "class M(Module):\n  __parameters__ = []\n")
    with pytest.raises(InputError, match="refusing to load"):
        read_torchscript_state_dict(path)


# ----------------------------------------------------------------------------- hl's own files

def _finished_run(mesh_file, folder: Path) -> Path:
    """A run directory with every output, made by the real command (1 iteration)."""
    run_dir = folder / "run"
    assert hl_main(["highlight", str(mesh_file), "--object", "ball", "--region", "top", "--clip", "hl-tiny:random",
                    "-o", str(run_dir), "--iterations", "1", "--primary-view", "0,0", "--bank-size", "16",
                    "--no-progress", "--device", "cpu"]) == 0
    return run_dir


@pytest.fixture(scope="module")
def finished_run(mesh_file, tmp_path_factory):
    return _finished_run(mesh_file, tmp_path_factory.mktemp("runs"))


def test_pickle_in_field_and_checkpoint_files(finished_run, tmp_path, marker, capsys):
    from hl.field import HighlightField

    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    payload = pickle.dumps(Payload(marker))

    (run_dir / "field.safetensors").write_bytes(payload)
    with pytest.raises(InputError, match="invalid field weights"):
        HighlightField.load(run_dir)
    try:
        from edits.cli import main as edit_main
    except ImportError:
        edit_main = None
    if edit_main is not None:
        capsys.readouterr()
        code = edit_main(["extrude", "--run", str(run_dir), "-o", str(tmp_path / "x.ply")])
        _expect_refused(code, capsys.readouterr().err, "field.safetensors")
        assert not (tmp_path / "x.ply").exists()

    (run_dir / "checkpoint.safetensors").write_bytes(payload)
    capsys.readouterr()
    code = hl_main(["highlight", "--resume", str(run_dir), "--no-progress"])
    _expect_refused(code, capsys.readouterr().err, "checkpoint.safetensors")


def test_pickled_probabilities(mesh_file, tmp_path, marker, capsys):
    n = len(trimesh.load(mesh_file, process=False).vertices)
    path = tmp_path / "p.npy"
    np.save(path, np.array([Payload(marker)] * n, dtype=object), allow_pickle=True)
    capsys.readouterr()
    code = hl_main(["render", str(mesh_file), "--probabilities", str(path), "-o", str(tmp_path / "x.png")])
    _expect_refused(code, capsys.readouterr().err, str(path), "never loaded")
    assert not (tmp_path / "x.png").exists()


def test_field_json_is_validated(finished_run, tmp_path):
    import json

    from hl.field import HighlightField

    folder = tmp_path / "field"
    folder.mkdir()
    for name in ("field.json", "field.safetensors"):
        shutil.copy(finished_run / name, folder / name)
    record = json.loads((folder / "field.json").read_text())
    for broken in ({**record, "mlp": {"width": "wide", "depth": 1}}, {**record, "mlp": {"width": 10**9, "depth": 1}},
                   {**record, "format": "something else"}, [1, 2, 3]):
        (folder / "field.json").write_text(json.dumps(broken))
        with pytest.raises(InputError):
            HighlightField.load(folder)


# ----------------------------------------------------------------------------- no unsafe loader in the code

UNSAFE = [
    (re.compile(r"\bpickle\.loads?\("), "pickle.load"),
    (re.compile(r"\b(?:cPickle|dill|joblib|marshal)\.loads?\("), "pickle-like loader"),
    (re.compile(r"\bjit\.load\("), "torch.jit.load runs the archive's code"),
    (re.compile(r"allow_pickle\s*=\s*True"), "numpy with allow_pickle=True"),
]


def _calls(text: str, name: str):
    """The full argument text of every ``name(`` call in ``text``."""
    for match in re.finditer(re.escape(name) + r"\(", text):
        depth, i = 1, match.end()
        while depth and i < len(text):
            depth += {"(": 1, ")": -1}.get(text[i], 0)
            i += 1
        yield text[match.end():i - 1]


def _code_only(path: Path) -> str:
    """The source without comments and string literals (docstrings may name what they avoid)."""
    import io
    import tokenize

    kept = [tok.string if tok.type not in (tokenize.COMMENT, tokenize.STRING) else '""'
            for tok in tokenize.generate_tokens(io.StringIO(path.read_text()).readline)]
    return " ".join(kept).replace(" . ", ".").replace(" (", "(").replace(" = ", "=")


def test_no_unsafe_loaders_in_the_code():
    problems = []
    for package in ("hl", "edits", "segmentation"):
        for path in sorted((ROOT / package).rglob("*.py")):
            code = _code_only(path)
            if path.name == "torchscript_weights.py":  # the one restricted unpickler, by design
                code = code.replace("pickle.Unpickler", "")
            for pattern, why in UNSAFE:
                for match in pattern.finditer(code):
                    problems.append(f"{path.relative_to(ROOT)}: {match.group(0)} ({why})")
            for args in _calls(code, "torch.load"):
                if not re.search(r"weights_only\s*=\s*True", args):
                    problems.append(f"{path.relative_to(ROOT)}: torch.load without weights_only=True")
    assert not problems, "\n".join(problems)
