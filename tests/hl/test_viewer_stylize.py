"""hl view shows a stylize run: colours on the displaced geometry, a toggle to the input, the loss curve."""

import numpy as np
import pytest
import trimesh

import hl
from hl.stylize.config import style_preset

pytest.importorskip("viser")


@pytest.fixture(scope="module")
def styled_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("view")
    mesh = folder / "blob.obj"
    m = trimesh.creation.icosphere(subdivisions=2)
    m.vertices *= [1.0, 0.8, 0.6]
    m.export(mesh)
    n = len(m.vertices)
    rng = np.random.default_rng(0)
    config = style_preset("fast", prompt="target")
    config.optim.iterations, config.views.primary_view, config.render.resolution = 4, (0.0, 0.2), 48
    hl.stylize(mesh, config=config, guidance=hl.StyleTargetGuidance(rng.random((n, 3)), 0.03 * rng.random(n)),
               run_dir=folder / "style", progress=False)
    return folder / "style", mesh


def test_reads_a_stylize_run(styled_run):
    from hl.viewer.items import STYLE, load_item

    run, mesh = styled_run
    item = load_item(run)
    assert item.kind == STYLE and item.guidance == "target" and len(item.history) == 4
    assert np.array_equal(item.V, hl.load_mesh(run / "styled.ply").V)
    assert np.array_equal(item.input_V, hl.load_mesh(mesh).V) and not np.array_equal(item.V, item.input_V)
    assert np.array_equal(item.colors, np.round(np.load(run / "colors.npy") * 255).astype(np.uint8))


def test_viewer_toggles_between_the_style_and_the_input(styled_run, tmp_path):
    from hl.viewer import Viewer, load_item

    run, _ = styled_run
    viewer = Viewer([load_item(run)], port=None, export_dir=tmp_path, poll=None)
    try:
        scene = viewer.scenes[0]
        assert "Style" in [h.label for h in viewer._item_gui] and viewer._h["run_plot"].visible
        # the style and the input share one frame: the input's normalised vertices under the displaced ones
        assert np.abs(scene.U - scene.U_input).max() > 0
        viewer._h["style_input"].value = True  # what ticking the box does
        assert scene.show_input
        viewer._h["style_input"].value = False
        assert not scene.show_input
        assert "prompt" not in viewer._h["run_info"].content and "target" in viewer._h["run_info"].content
    finally:
        viewer.stop()
