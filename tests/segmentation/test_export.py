"""Export: labels and faces stay aligned; parts hold every face exactly once."""

import json
from collections import Counter

import numpy as np
import pytest
import trimesh

from segmentation import segment
from segmentation.export import class_colors, export_segmentation, part_filenames


def face_keys(V, F):
    """Each face as a sorted tuple of its corner positions, independent of indexing.

    As float32: trimesh writes PLY coordinates in single precision."""
    corners = np.asarray(V, np.float64)[F].astype(np.float32)
    return [tuple(sorted(map(tuple, tri))) for tri in corners]


@pytest.fixture
def three_class(blobs):
    V, F = blobs
    z, x = V[:, 2], V[:, 0]
    P = np.c_[z > 0.2, (z <= 0.2) & (x > 0), (z <= 0.2) & (x <= 0)].astype(np.float32) * 0.8 + 0.1
    return segment(V, F, P, names=["head", "left arm", "right/arm"], smoothness=0.02)


def test_outputs_line_up_with_the_input_faces(three_class, tmp_path):
    seg = three_class
    written = export_segmentation(seg, tmp_path / "out", render=False)
    out = tmp_path / "out"
    labels = np.load(out / "labels.npy")
    assert labels.dtype == np.int64 and np.array_equal(labels, seg.labels)
    vl = np.load(out / "vertex_labels.npy")
    assert vl.shape == (len(seg.V),) and vl.dtype == np.int64

    # segmentation.ply: same faces in the same order, each coloured with its class colour
    ply = trimesh.load(out / "segmentation.ply", process=False)
    assert np.array_equal(np.asarray(ply.faces), seg.F)
    assert np.allclose(np.asarray(ply.vertices), seg.V)
    colors = class_colors(seg.names)
    assert np.array_equal(np.asarray(ply.visual.face_colors), colors[labels])

    record = json.loads((out / "labels.json").read_text())
    assert record["labels"] == {"0": "head", "1": "left arm", "2": "right/arm"}
    assert sum(record["area_share"].values()) == pytest.approx(1.0, abs=1e-5)
    assert record["n_faces_per_class"]["head"] == int(np.sum(labels == 0))
    assert record["graph_cut"]["energy_after"] <= record["graph_cut"]["energy_before"]
    assert set(written) >= {"labels", "vertex_labels", "json", "mesh", "parts"}


def test_parts_hold_every_face_exactly_once(three_class, tmp_path):
    seg = three_class
    export_segmentation(seg, tmp_path, render=False)
    record = json.loads((tmp_path / "labels.json").read_text())
    assert sorted(record["parts"].values()) == sorted(f"parts/{f}" for f in part_filenames(seg.names))
    together = Counter()
    for name, rel in record["parts"].items():
        part = trimesh.load(tmp_path / rel, process=False)
        k = seg.names.index(name)
        keys = face_keys(np.asarray(part.vertices), np.asarray(part.faces))
        assert Counter(keys) == Counter(face_keys(seg.V, seg.F[seg.labels == k]))
        assert len(np.unique(np.asarray(part.faces))) == len(part.vertices)  # no unused vertices
        together.update(keys)
    assert together == Counter(face_keys(seg.V, seg.F))


def test_reexport_removes_parts_that_are_gone(three_class, tmp_path):
    seg = three_class
    export_segmentation(seg, tmp_path, render=False)
    assert len(list((tmp_path / "parts").glob("*.ply"))) == 3
    seg.labels = np.zeros_like(seg.labels)  # everything is "head" now
    export_segmentation(seg, tmp_path, render=False)
    assert [p.name for p in (tmp_path / "parts").glob("*.ply")] == ["head.ply"]
    assert json.loads((tmp_path / "labels.json").read_text())["n_faces_per_class"]["left arm"] == 0


def test_part_filenames_are_safe_and_unique():
    names = part_filenames(["head", "left arm", "a/b", "../x", "Head", ""])
    assert names[:4] == ["head.ply", "left_arm.ply", "a_b.ply", "x.ply"]
    assert len({n.lower() for n in names}) == len(names)
    assert all("/" not in n for n in names)


def test_render_has_a_legend(three_class, tmp_path):
    from PIL import Image

    export_segmentation(three_class, tmp_path, render=True)
    image = np.asarray(Image.open(tmp_path / "renders" / "segmentation.png").convert("RGB"))
    assert image.shape[0] > 100 and image.shape[1] > 4 * image.shape[0] / 2
    colors = class_colors(three_class.names)[:, :3]
    for c in colors:  # legend patches (and the render) show every class colour
        assert np.any(np.all(image == c, axis=-1))
