"""The paper's pipeline: `hl stylize` makes the style, `hl-edit style` keeps it in a highlighted region.

hl stylize (target guidance through the Python API, since no CLIP weights
here) -> ``hl-edit style MESH --style RUN/styled.ply --run HIGHLIGHT_RUN``:
inside the region the output is the stylization, outside it the input,
exactly (positions bit for bit, colours byte for byte).
"""

import numpy as np
import trimesh

import hl
from edits.cli import main as edit_main
from hl.cli import main as hl_main
from hl.highlighted_mesh import GRAY
from hl.stylize.config import style_preset


def test_stylize_then_hl_edit_style(tmp_path):
    mesh = tmp_path / "blob.obj"
    m = trimesh.creation.icosphere(subdivisions=2)
    m.vertices *= [1.0, 0.8, 0.6]
    m.export(mesh)
    V, F = hl.load_mesh(mesh).V, hl.load_mesh(mesh).F
    rng = np.random.default_rng(3)
    config = style_preset("fast", prompt="target")
    config.optim.iterations, config.views.primary_view, config.render.resolution = 6, (0.0, 0.2), 48
    guidance = hl.StyleTargetGuidance(rng.random((len(V), 3)), 0.03 * rng.random(len(V)))
    hl.stylize(mesh, config=config, guidance=guidance, run_dir=tmp_path / "style", progress=False)
    assert hl_main(["highlight", str(mesh), "-o", str(tmp_path / "top"), "--object", "blob", "--region", "top",
                    "--clip", "hl-tiny:random", "--iterations", "2", "--no-progress", "--bank-size", "4",
                    "--primary-view", "0,0"]) == 0
    out = tmp_path / "out.ply"
    assert edit_main(["style", str(mesh), "--style", str(tmp_path / "style" / "styled.ply"), "--run",
                      str(tmp_path / "top"), "-o", str(out)]) == 0

    inside = np.load(tmp_path / "top" / "probabilities.npy") >= 0.5
    assert 0 < inside.sum() < len(V)
    styled = trimesh.load(tmp_path / "style" / "styled.ply", process=False)
    result = trimesh.load(out, process=False)
    got_V, got_rgb = hl.load_mesh(out).V, np.asarray(result.visual.vertex_colors)[:, :3]
    assert np.array_equal(hl.load_mesh(out).F, F)
    assert np.array_equal(got_V[inside], hl.load_mesh(tmp_path / "style" / "styled.ply").V[inside])
    assert np.array_equal(got_rgb[inside], np.asarray(styled.visual.vertex_colors)[inside, :3])
    assert np.array_equal(got_V[~inside], V[~inside])
    assert np.all(got_rgb[~inside] == np.round(GRAY * 255).astype(np.uint8))
    assert not np.array_equal(got_V[inside], V[inside])  # the style moved the region's vertices
