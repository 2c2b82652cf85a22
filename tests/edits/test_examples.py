"""The examples/edit_*.py scripts run end to end and write meshes plus a before/after picture."""

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
OPS = ("extrude", "stretch", "delete", "select", "subdivide", "remesh", "decimate", "transfer")


@pytest.fixture
def run_example(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))

    def run(name, *args):
        monkeypatch.setattr(sys, "argv", [name, "--out", str(tmp_path), *args])
        runpy.run_path(str(EXAMPLES / name), run_name="__main__")
        return tmp_path

    return run


@pytest.mark.parametrize("op", OPS)
def test_example_per_operation(run_example, op):
    from hl.highlighted_mesh import HighlightedMesh

    out = run_example(f"edit_{op}.py")
    picture = out / f"{op}_before_after.png"
    assert picture.is_file() and picture.stat().st_size > 10_000
    meshes = [p for p in out.glob("*.ply") if p.name != "cow_head.ply"]
    assert meshes
    for path in meshes:
        hm = HighlightedMesh.load(path)
        assert len(hm.p) == len(hm.V)
