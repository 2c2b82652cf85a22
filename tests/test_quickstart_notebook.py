"""examples/quickstart.ipynb runs top to bottom, headless (nbclient + ipykernel), and says what made its pictures.

Two runs, a handful of iterations each: with the tiny random CLIP (the CLIP path; CI has no
weights) and with CLIP weights that cannot be had (``auto`` offline: the TargetGuidance path that
a user without network gets). Any error cell fails the test. The executed copy goes only to
pytest's temporary folder; the committed notebook carries no outputs.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOK = Path(__file__).parents[1] / "examples" / "quickstart.ipynb"
ITERATIONS = "4"


def test_committed_notebook_has_no_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert code, "no code cells"
    for cell in code:
        assert cell.outputs == [] and cell.execution_count is None, f"strip the outputs of: {cell.source[:60]!r}"


def kernel_here(tmp_path: Path, monkeypatch) -> str:
    """A kernel spec that starts this very interpreter (not whichever `python` is first on PATH)."""
    spec = tmp_path / "jupyter" / "kernels" / "hl-test"
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "hl test", "language": "python"}))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    return "hl-test"


def execute(tmp_path: Path, monkeypatch, clip: str) -> tuple[list, Path]:
    """Run the notebook in ``tmp_path``; return its code cells (with outputs) and the executed copy's path."""
    kernel = kernel_here(tmp_path, monkeypatch)
    monkeypatch.setenv("HL_NOTEBOOK_CLIP", clip)
    monkeypatch.setenv("HL_NOTEBOOK_ITERATIONS", ITERATIONS)
    monkeypatch.setenv("HL_NOTEBOOK_DIR", str(tmp_path / "out"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")  # never reach for weights, here or in CI
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))  # an empty cache: 'auto' finds no weights
    monkeypatch.delenv("HL_CLIP_CHECKPOINT", raising=False)
    monkeypatch.delenv("HL_SHOW", raising=False)
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, kernel_name=kernel, timeout=300, allow_errors=True,
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    executed = tmp_path / "executed.ipynb"
    nbformat.write(nb, executed)
    cells = [cell for cell in nb.cells if cell.cell_type == "code"]
    errors = [(cell.source.splitlines()[0], out.ename, out.evalue) for cell in cells for out in cell.outputs
              if out.output_type == "error"]
    assert not errors, f"error cells (executed copy: {executed}): {errors}"
    return cells, executed


def text(cell, name: str = "stdout") -> str:
    return "".join(out.text for out in cell.outputs if out.output_type == "stream" and out.name == name)


def displays(cell) -> list[dict]:
    return [out.data for out in cell.outputs if out.output_type in ("display_data", "execute_result")]


def check_pictures_are_labelled(cells, label: str) -> None:
    """Every picture made after the setup names the guidance: in its own title or in a caption before it."""
    pictures = 0
    for cell in cells:
        caption = None
        for data in displays(cell):
            if "text/markdown" in data:
                caption = data["text/markdown"]
            if "image/png" not in data:
                continue
            pictures += 1
            title = data.get("text/plain", "")
            if title.startswith("the cow ("):  # the bare mesh, before any optimisation
                continue
            assert label in title or (caption is not None and label in caption), \
                f"unlabelled picture in the cell starting {cell.source.splitlines()[0]!r}"
            caption = None
    assert pictures >= 9


def check_common(cells) -> None:
    source = {cell.source: cell for cell in cells}
    threed = [d for cell in cells for d in displays(cell) if "text/html" in d and "__VISER_EMBED_DATA__" in d["text/html"]]
    assert len(threed) == 4, "the cow, the highlight, the parts and the stylization in 3D"
    slider = [d for cell in cells for d in displays(cell) if "application/vnd.jupyter.widget-view+json" in d
              and "image/png" in d]
    assert len(slider) == 1, "the threshold slider, with its picture"
    segment = next(cell for src, cell in source.items() if "segmentation.segment(" in src)
    assert "graph cut" in text(segment)
    stylize = next(cell for src, cell in source.items() if "hl.stylize(" in src)
    shown = displays(stylize)
    assert any("image/png" in d for d in shown) and any("__VISER_EMBED_DATA__" in d.get("text/html", "")
                                                        for d in shown), "final.png and the styled cow in 3D"


def check_stylization(out: Path, guidance: str) -> None:
    """The notebook's stylization: inside the head (blended by p), the set iterations, the guidance recorded."""
    import numpy as np

    run = out / "cow-bricks"
    config = json.loads((run / "config.json").read_text())
    assert config["optim"]["iterations"] == int(ITERATIONS) and config["within"]["mode"] == "soft"
    assert json.loads((run / "style_field.json").read_text())["meta"]["guidance"] == guidance
    colors, p = np.load(run / "colors.npy"), np.load(run / "within_probabilities.npy")
    assert colors.shape == (len(p), 3) and np.array_equal(p, np.load(out / "cow-head" / "probabilities.npy"))


def test_quickstart_random_clip(tmp_path, monkeypatch):
    cells, _ = execute(tmp_path, monkeypatch, "hl-tiny:random")
    setup = next(cell for cell in cells if "hl.load_clip(" in cell.source)
    assert "guidance: RANDOM CLIP weights (hl-tiny:random): a smoke test" in text(setup)
    assert "No CLIP weights here" not in text(setup)
    check_pictures_are_labelled(cells, "RANDOM CLIP weights (hl-tiny:random)")
    check_common(cells)
    config = json.loads((tmp_path / "out" / "cow-head" / "config.json").read_text())
    assert config["clip"] == "hl-tiny:random" and config["optim"]["iterations"] == int(ITERATIONS)
    field = json.loads((tmp_path / "out" / "cow-head" / "field.json").read_text())
    assert field["meta"]["guidance"] == "clip"
    check_stylization(tmp_path / "out", "clip")


def test_quickstart_without_weights_uses_target_guidance(tmp_path, monkeypatch):
    cells, _ = execute(tmp_path, monkeypatch, "auto")
    setup = next(cell for cell in cells if "hl.load_clip(" in cell.source)
    device, why, guidance = text(setup).splitlines()  # one line says why there is no CLIP, and what instead
    assert device.startswith("device cpu; CLIP's image encoder in")
    assert why.startswith("No CLIP weights here (could not fetch CLIP weights 'ViT-B-32:openai'")
    assert why.endswith("every optimisation below uses TargetGuidance instead.")
    assert guidance == "guidance: TargetGuidance: fitted to a region made in code, not CLIP"
    check_pictures_are_labelled(cells, "TargetGuidance")
    check_common(cells)
    field = json.loads((tmp_path / "out" / "cow-head" / "field.json").read_text())
    assert field["meta"]["guidance"] == "target"
    check_stylization(tmp_path / "out", "target")
    assert (tmp_path / "out" / "cow-parts" / "renders" / "segmentation.png").is_file()
    assert not (NOTEBOOK.parent / "hl-quickstart").exists()  # nothing written beside the committed notebook
