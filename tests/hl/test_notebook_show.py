"""hl.show and hl.threshold_slider: the 3D page (viser's embedding), the PNG fallback, the slider.

The 3D page is checked by decoding the scene viser inlines into it (its ``.viser`` serialisation:
zstd over msgpack) and reading the GLB back with trimesh: the mesh must be there, in the
normalised frame, with the region's colours. The picture is checked by its pixels.
"""

from __future__ import annotations

import base64
import html
import io
import re
import sys
from types import SimpleNamespace

import numpy as np
import pytest

import hl
from hl.highlighted_mesh import GRAY, HIGHLIGHT
from hl.normalize import Normalizer
from hl.viewer import notebook
from hl.viewer.colors import srgb_to_linear


@pytest.fixture(scope="module")
def cow():
    return hl.load_mesh(hl.example_mesh("cow"))


@pytest.fixture(scope="module")
def head(cow):
    """The cow with p = 1 on its head (z > 0.52), 0 elsewhere."""
    return hl.HighlightedMesh(cow.V, cow.F, (cow.V[:, 2] > 0.52).astype(np.float32))


def scene_messages(bundle: dict) -> list[dict]:
    """The viser messages inlined in the text/html of a MeshView bundle."""
    import msgspec
    import zstandard

    page = html.unescape(re.search(r'srcdoc="([^"]*)"', bundle["text/html"]).group(1))
    data = base64.b64decode(re.search(r'__VISER_EMBED_DATA__="([^"]+)"', page).group(1))
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=int.from_bytes(data[:8], "little"))
    n = int.from_bytes(inner[:8], "little")
    return [message for _, message in msgspec.msgpack.decode(inner[8:8 + n])["messages"]]


def png_pixels(b64: str) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(base64.b64decode(b64))).convert("RGB")).astype(np.int64)


def yellow(pixels: np.ndarray) -> int:
    """Pixels of the shaded highlight colour (green well above blue; gray has r = g = b)."""
    return int(((pixels[..., 1] - pixels[..., 2]) > 80).sum())


def test_3d_page_holds_the_mesh_with_the_region_colours(cow, head):
    import trimesh

    bundle = notebook.mesh_view(head, mode="3d")._repr_mimebundle_()
    assert {"text/html", "image/png", "text/plain"} <= set(bundle)
    glbs = [m for m in scene_messages(bundle) if m["type"] == "GlbMessage" and m["name"] == "/items/0/mesh"]
    assert len(glbs) == 1
    scene = trimesh.load(io.BytesIO(glbs[0]["props"]["glb_data"]), file_type="glb")
    (mesh,) = scene.geometry.values()
    assert len(mesh.vertices) == cow.n_vertices and len(mesh.faces) == cow.n_faces
    np.testing.assert_allclose(mesh.vertices, Normalizer.fit(cow.V, "y").to_unit(cow.V), atol=1e-5)
    colors = np.asarray(mesh.visual.vertex_attributes["color"])[:, :3]
    expect = srgb_to_linear(np.round(np.where(head.mask[:, None], HIGHLIGHT, GRAY) * 255).astype(np.uint8))
    np.testing.assert_array_equal(colors, expect)
    assert f"[{cow.n_vertices} vertices, {cow.n_faces} faces]" in bundle["text/plain"]
    assert "p \u2265 0.5" in html.unescape(bundle["text/html"])  # the title, above the page


def test_picture_shows_the_region_and_nothing_when_p_is_zero(cow, head):
    lit = png_pixels(notebook.mesh_view(head, mode="png")._repr_mimebundle_()["image/png"])
    none = hl.HighlightedMesh(cow.V, cow.F, np.zeros(cow.n_vertices, np.float32))
    dark = png_pixels(notebook.mesh_view(none, mode="png")._repr_mimebundle_()["image/png"])
    assert yellow(lit) > 2000
    assert yellow(dark) == 0
    assert (dark < 250).any()  # the gray cow is drawn


def test_png_mode_and_missing_viser_leave_the_3d_page_out(monkeypatch, head):
    assert "text/html" not in notebook.mesh_view(head, mode="png")._repr_mimebundle_()
    monkeypatch.setenv("HL_SHOW", "png")
    assert "text/html" not in notebook.mesh_view(head)._repr_mimebundle_()
    monkeypatch.delenv("HL_SHOW")
    monkeypatch.setitem(sys.modules, "viser", None)  # import viser now fails
    assert notebook.resolve_mode("auto") == "png"
    assert "text/html" not in notebook.mesh_view(head)._repr_mimebundle_()
    with pytest.raises(hl.InputError, match="needs viser"):
        notebook.mesh_view(head, mode="3d")


def test_bad_mode_is_one_input_error(monkeypatch, head):
    monkeypatch.setenv("HL_SHOW", "vr")
    with pytest.raises(hl.InputError, match="HL_SHOW"):
        hl.show(head)
    with pytest.raises(hl.InputError, match="cannot show a dict"):
        notebook.mesh_view({"V": 1}, mode="png")
    with pytest.raises(hl.InputError, match="threshold"):
        notebook.mesh_view(head, threshold=1.5, mode="png")


def test_show_displays_one_view_and_result_show_uses_the_run_threshold(monkeypatch, cow):
    import IPython.display

    shown = []
    monkeypatch.setattr(IPython.display, "display", lambda obj: shown.append(obj))
    ramp = np.clip((cow.V[:, 2] + 0.9) / 1.8, 0, 1).astype(np.float32)
    config = hl.preset("paper", object="cow", region="front")
    config.threshold = 0.8
    result = hl.Highlight(hl.HighlightedMesh(cow.V, cow.F, ramp), config)
    hl.show(result.mesh, mode="png")
    result.show(mode="png")
    assert len(shown) == 2 and all(isinstance(v, notebook.MeshView) for v in shown)
    assert "p \u2265 0.5" in shown[0].title and "p \u2265 0.8" in shown[1].title
    assert config.prompt in shown[1].title
    assert yellow(png_pixels(shown[0]._repr_mimebundle_()["image/png"])) > \
        yellow(png_pixels(shown[1]._repr_mimebundle_()["image/png"]))


def test_inputs_path_tuple_and_own_colours(tmp_path, cow, head):
    head.save(tmp_path / "head.ply")
    from_file = notebook.resolve(tmp_path / "head.ply")
    np.testing.assert_array_equal(from_file.item.p, head.p)
    bare = notebook.resolve((cow.V, cow.F))
    assert bare.item.p is None and (bare.colors == bare.colors[0]).all()  # all gray
    red = np.tile([1.0, 0.0, 0.0], (cow.n_vertices, 1))
    styled = notebook.resolve(SimpleNamespace(mesh=SimpleNamespace(V=cow.V, F=cow.F), colors=red))
    assert (styled.colors == [255, 0, 0]).all()
    with pytest.raises(hl.InputError, match="per vertex"):
        notebook.resolve(head, colors=red[:10])


def test_threshold_slider_widget_follows_its_value(cow):
    pytest.importorskip("ipywidgets")
    ramp = np.clip((cow.V[:, 2] + 0.9) / 1.8, 0, 1).astype(np.float32)
    slider = notebook.ThresholdSlider(hl.HighlightedMesh(cow.V, cow.F, ramp), 0.5)
    assert slider.widget is not None and slider.value == 0.5
    before = slider._image.value
    slider._slider.value = 0.9  # what moving it in the page does
    assert slider.value == 0.9 and slider._image.value != before
    assert slider._image.value == slider.png(0.9)
    bundle = slider._repr_mimebundle_()
    assert "application/vnd.jupyter.widget-view+json" in bundle and "image/png" in bundle
    assert bundle["text/plain"].endswith(slider.describe(0.9))  # what renderers without widgets print
    more, fewer = (yellow(slider.render(t)) for t in (0.3, 0.9))
    assert more > fewer > 0
    assert "p \u2265 0.90" in slider.describe(0.9)


def test_threshold_slider_static_without_ipywidgets(monkeypatch, cow, head):
    import IPython.display

    shown = []
    monkeypatch.setattr(IPython.display, "display", lambda obj: shown.append(obj))
    monkeypatch.setitem(sys.modules, "ipywidgets", None)
    picker = hl.threshold_slider(head, value=0.4, title="head")
    assert shown == [picker] and picker.widget is None and picker.value == 0.4
    bundle = picker._repr_mimebundle_()
    assert set(bundle) == {"text/plain", "image/png"}
    assert yellow(png_pixels(bundle["image/png"])) > 0
    picker.value = 0.6
    assert picker.value == 0.6
    with pytest.raises(hl.InputError, match="no probabilities"):
        notebook.ThresholdSlider((cow.V, cow.F), 0.5, static=True)
    with pytest.raises(hl.InputError, match="threshold"):
        picker.value = 1.0
