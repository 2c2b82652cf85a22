"""renders/final.png says what it shows: prompt (or guidance), share highlighted, threshold."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import trimesh
from PIL import Image

import hl
from hl.highlighted_mesh import HighlightedMesh
from hl.run_dir import final_caption


def _square_result(p, threshold: float):
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 3]])  # vertices 0 and 2 own a third of the area each, 1 and 3 a sixth
    config = SimpleNamespace(threshold=threshold, prompt="A 3D render of a gray square with highlighted corner")
    return SimpleNamespace(mesh=HighlightedMesh(V, F, np.asarray(p, np.float32)), config=config, iterations_done=7)


def test_caption_names_the_prompt_the_share_and_the_threshold():
    result = _square_result([0.69, 0.7, 0.1, 0.2], threshold=0.7)  # only vertex 1 reaches 0.7
    caption = final_caption(result, "clip")
    assert caption.splitlines()[0] == "A 3D render of a gray square with highlighted corner"
    assert "25.0% of the vertices" in caption and "(16.7% of the surface)" in caption
    assert "p \u2265 0.7" in caption and "7 iterations" in caption
    assert final_caption(result, "target").splitlines()[0] == "target guidance"


def test_final_png_carries_the_caption(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=1)
    V = np.asarray(sphere.vertices)
    config = hl.preset("paper")
    config.optim.iterations, config.views.bank_size, config.device = 1, 16, "cpu"
    hl.highlight(hl.validate_mesh(V, sphere.faces), config=config, guidance=hl.TargetGuidance((V[:, 1] > 0).astype(np.float32)),
                 run_dir=tmp_path / "run", progress=False)
    image = np.asarray(Image.open(tmp_path / "run" / "renders" / "final.png").convert("L"))
    views_height = 2 * 320  # two rows of three 320-pixel views
    assert image.shape[0] > views_height + 20, image.shape  # a strip for the caption
    strip = image[: image.shape[0] - views_height]
    assert (strip < 100).sum() > 200  # dark text on the white strip
