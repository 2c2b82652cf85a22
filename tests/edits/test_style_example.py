"""examples/stylize_cow.py runs end to end (coarser, for speed) and its outputs hold what it says."""

import runpy
import sys
from pathlib import Path

import numpy as np

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_stylize_cow_example(tmp_path, monkeypatch, capsys):
    import trimesh

    from edits.styled import load_styled
    from hl.highlighted_mesh import GRAY

    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.setattr(sys, "argv", ["stylize_cow.py", "--out", str(tmp_path), "--levels", "1"])
    runpy.run_path(str(EXAMPLES / "stylize_cow.py"), run_name="__main__")
    assert "hl-edit compose" in capsys.readouterr().out
    picture = tmp_path / "stylize_cow.png"
    assert picture.is_file() and picture.stat().st_size > 50_000
    brick, head = load_styled(tmp_path / "brick.ply"), np.load(tmp_path / "head.npy")
    hard = load_styled(tmp_path / "cow_brick_head_hard.ply")
    inside = head >= 0.5
    assert 0 < inside.sum() < len(head)
    np.testing.assert_array_equal(hard.look.vertex_colors[inside], brick.look.vertex_colors[inside])
    assert np.all(np.round(hard.look.vertex_colors[~inside] * 255) == np.round(GRAY * 255))
    composed = trimesh.load(tmp_path / "cow_composed.glb", process=False, force="mesh")
    assert composed.visual.kind == "vertex" and len(composed.vertices) == len(head)
    legs = np.load(tmp_path / "legs.npy") >= 0.5
    moss = load_styled(tmp_path / "moss.ply")
    np.testing.assert_array_equal(np.asarray(composed.visual.vertex_colors)[legs, :3],
                                  np.round(moss.look.vertex_colors[legs] * 255))
