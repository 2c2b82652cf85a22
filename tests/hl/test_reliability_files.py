"""Atomic writes and validated checkpoints (fast unit checks behind the CLI guarantees)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import torch

from hl.atomic import atomic_path, check_writable_dir, write_text_atomic
from hl.checkpoint import TrainingState, load_checkpoint, save_checkpoint
from hl.errors import InputError
from hl.field import FieldMLP


def _entries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("failure", [RuntimeError, KeyboardInterrupt])
def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, failure):
    target = tmp_path / "out.json"
    target.write_text("old")
    with pytest.raises(failure):
        with atomic_path(target) as tmp:
            tmp.write_text("half of the new")
            raise failure()
    assert target.read_text() == "old"
    assert _entries(tmp_path) == ["out.json"]


def test_new_files_get_ordinary_permissions_and_replaced_files_keep_theirs(tmp_path):
    mask = os.umask(0o027)
    try:
        write_text_atomic(tmp_path / "new.txt", "x")
    finally:
        os.umask(mask)
    assert (tmp_path / "new.txt").stat().st_mode & 0o777 == 0o640
    kept = tmp_path / "kept.txt"
    kept.write_text("a")
    kept.chmod(0o604)
    write_text_atomic(kept, "b")
    assert kept.read_text() == "b" and kept.stat().st_mode & 0o777 == 0o604


def test_writing_onto_a_directory_or_into_a_missing_folder(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(InputError, match="is a directory"):
        write_text_atomic(tmp_path / "d", "x")
    with pytest.raises(InputError, match="does not exist"):
        write_text_atomic(tmp_path / "missing" / "x.txt", "x")
    with pytest.raises(InputError, match="not a directory"):
        check_writable_dir(_file(tmp_path))
    assert _entries(tmp_path) == ["d", "f"]


def _file(folder: Path) -> Path:
    path = folder / "f"
    path.write_text("")
    return path


# ----------------------------------------------------------------------------- checkpoints

def _state(width=8, depth=1, steps=2):
    torch.manual_seed(0)
    mlp = FieldMLP(width, depth)
    opt = torch.optim.Adam(mlp.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(1)
    for _ in range(steps):
        loss = mlp(torch.rand(5, 3, generator=gen)).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    history = [{"iteration": i + 1, "loss": 0.5, "similarity": 0.1, "seconds": 0.01} for i in range(steps)]
    return mlp, opt, gen, TrainingState(steps, history, [(0, torch.zeros(4))])


def _fresh(width=8, depth=1):
    mlp = FieldMLP(width, depth)
    return mlp, torch.optim.Adam(mlp.parameters(), lr=1e-3), torch.Generator()


def test_checkpoint_round_trip_is_exact(tmp_path):
    mlp, opt, gen, state = _state()
    path = save_checkpoint(tmp_path / "c.safetensors", mlp, opt, gen, state)
    mlp2, opt2, gen2 = _fresh()
    loaded = load_checkpoint(path, mlp2, opt2, gen2, n_vertices=4)
    assert loaded.iteration == 2 and loaded.history == state.history
    for a, b in zip(mlp.state_dict().values(), mlp2.state_dict().values()):
        assert torch.equal(a, b)
    assert torch.equal(gen.get_state(), gen2.get_state())
    for s1, s2 in zip(opt.state.values(), opt2.state.values()):
        assert all(torch.equal(s1[k], s2[k]) for k in ("step", "exp_avg", "exp_avg_sq"))


def _rewrite_meta(path: Path, change) -> None:
    from safetensors import safe_open
    from safetensors.torch import save_file

    with safe_open(str(path), framework="pt") as f:
        meta = json.loads(f.metadata()["hl"])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    change(meta, tensors)
    save_file(tensors, str(path), metadata={"hl": json.dumps(meta)})


@pytest.mark.parametrize("change, problem", [
    (lambda m, t: m.update(iteration=-1), "iteration"),
    (lambda m, t: m.update(iteration="3"), "iteration"),
    (lambda m, t: m.update(history=[{"iteration": 1}]), "history"),
    (lambda m, t: m.update(history=[{"iteration": 1, "loss": "x", "similarity": 0, "seconds": 0}] * 2), "history"),
    (lambda m, t: m.update(snapshot_iterations=[99]), "snapshot_iterations"),
    (lambda m, t: m.update(param_groups=[]), "param_groups"),
    (lambda m, t: t.update({"field.net.0.weight": torch.zeros(3, 3)}), "shape"),
    (lambda m, t: t.update({"field.net.0.weight": torch.full_like(t["field.net.0.weight"], float("nan"))}), "NaN"),
    (lambda m, t: t.update({"adam.0.exp_avg": torch.zeros(1)}), "adam.0.exp_avg"),
    (lambda m, t: t.update({"adam.99.step": torch.zeros(())}), "adam.99"),
    (lambda m, t: t.pop("rng.sampling"), "rng.sampling"),
    (lambda m, t: t.update({"rng.sampling": torch.zeros(3, dtype=torch.uint8)}), "damaged"),
])
def test_tampered_checkpoint_is_an_input_error(tmp_path, change, problem):
    mlp, opt, gen, state = _state()
    path = save_checkpoint(tmp_path / "c.safetensors", mlp, opt, gen, state)
    _rewrite_meta(path, change)
    with pytest.raises(InputError, match="damaged or not an hl checkpoint") as info:
        load_checkpoint(path, *_fresh())
    assert problem in str(info.value)


def test_checkpoint_of_another_architecture_or_mesh(tmp_path):
    mlp, opt, gen, state = _state()
    path = save_checkpoint(tmp_path / "c.safetensors", mlp, opt, gen, state)
    with pytest.raises(InputError, match="other layers|shape"):
        load_checkpoint(path, *_fresh(width=8, depth=2))
    with pytest.raises(InputError, match="snapshot"):
        load_checkpoint(path, *_fresh(), n_vertices=5)
    with pytest.raises(InputError, match="no checkpoint"):
        load_checkpoint(tmp_path / "none.safetensors", *_fresh())
