"""edits.compose: labels (crisp per face), probabilities (hard and soft), K = 1 equals style, texture space."""

import json

import numpy as np
import pytest

from edits import Look, compose, load_labels, style
from edits.styled import StyledHighlightedMesh, StyledMesh
from hl.errors import InputError
from hl.highlighted_mesh import GRAY, HighlightedMesh
from tests.edits.conftest import area_weighted_normals
from tests.edits.styled_meshes import noise_texture, torus

COLOURS = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture
def three_styles(bumpy):
    """Three same-vertex styles: one flat colour each, and each pushed out by a different amount."""
    V, F = bumpy
    N = area_weighted_normals(V, F)
    return [StyledMesh(V + 0.01 * (k + 1) * N, F, Look(vertex_colors=np.tile(COLOURS[k], (len(V), 1))))
            for k in range(3)]


def _face_labels(V, F):
    """0, 1, 2 by the face centroid's x (three bands)."""
    x = V[F].mean(axis=1)[:, 0]
    return np.digitize(x, np.quantile(x, [1 / 3, 2 / 3])).astype(np.int64)


def test_with_labels_every_face_has_its_labels_colour(bumpy, three_styles, tmp_path):
    import trimesh

    V, F = bumpy
    labels = _face_labels(V, F)
    out = compose(HighlightedMesh(V, F, np.zeros(len(V), np.float32)), three_styles, labels)
    assert out.look.kind == "corner"
    np.testing.assert_array_equal(out.look.corner_colors, np.repeat(COLOURS[labels][:, None, :], 3, axis=1))
    np.testing.assert_array_equal(out.F, F)
    # positions: a vertex inside one label takes that style's; a boundary vertex the mean (no crack)
    per_vertex = [set(labels[np.any(F == v, axis=1)]) for v in range(len(V))]
    for v in (v for v, ls in enumerate(per_vertex) if len(ls) == 1):
        np.testing.assert_array_equal(out.V[v], three_styles[next(iter(per_vertex[v]))].V[v])
    boundary = [v for v, ls in enumerate(per_vertex) if len(ls) > 1]
    assert boundary
    for v in boundary:
        np.testing.assert_allclose(out.V[v], np.mean([three_styles[k].V[v] for k in per_vertex[v]], axis=0))
    out.save(tmp_path / "c.ply")                                   # the file shows every face in its colour
    reread = trimesh.load(tmp_path / "c.ply", process=False)
    corner = np.asarray(reread.visual.vertex_colors)[:, :3][reread.faces]
    assert np.all(corner == np.round(COLOURS[labels] * 255)[:, None, :])


def test_label_minus_one_keeps_the_base(bumpy, three_styles):
    V, F = bumpy
    labels = _face_labels(V, F) - 1                                # band 0 becomes "none"
    base = StyledHighlightedMesh(V, F, np.zeros(len(V), np.float32), None, Look(vertex_colors=np.full((len(V), 3), 0.3)))
    out = compose(base, three_styles[:2], labels)
    assert np.all(out.look.corner_colors[labels == -1] == 0.3)
    untouched = ~np.isin(np.arange(len(V)), F[labels >= 0])
    assert untouched.any() and out.V[untouched].tobytes() == V[untouched].tobytes()
    assert np.all(out.p[untouched] == 0) and np.all(out.p[F[labels >= 0].ravel()] == 1)


def test_probabilities_take_the_highest_and_leave_the_rest_to_the_base(bumpy, three_styles):
    V, F = bumpy
    P = np.stack([np.clip(V[:, 0], 0, 1), np.clip(-V[:, 0], 0, 1), np.full(len(V), 0.4)], axis=1).astype(np.float32)
    out = compose(HighlightedMesh(V, F, np.zeros(len(V), np.float32)), three_styles, list(P.T))
    best = np.argmax(P, axis=1)
    claimed = P.max(axis=1) >= 0.5
    assert claimed.any() and (~claimed).any()
    expected = np.where(claimed[:, None], COLOURS[best], GRAY)
    np.testing.assert_array_equal(out.look.vertex_colors, expected)
    for k in range(3):
        rows = claimed & (best == k)
        np.testing.assert_array_equal(out.V[rows], three_styles[k].V[rows])
    assert out.V[~claimed].tobytes() == V[~claimed].tobytes()
    np.testing.assert_array_equal(out.p, P.max(axis=1))


def test_soft_blends_by_p(bumpy, three_styles):
    V, F = bumpy
    P = np.stack([np.full(len(V), 0.3), np.full(len(V), 0.2), np.linspace(0, 1, len(V))], axis=1)
    out = compose(HighlightedMesh(V, F, np.zeros(len(V), np.float32)), three_styles, P, soft=True)
    total = P.sum(axis=1, keepdims=True)
    w = P / np.maximum(total, 1)
    expected = (w @ COLOURS) + np.clip(1 - w.sum(1, keepdims=True), 0, 1) * GRAY
    np.testing.assert_allclose(out.look.vertex_colors, expected, atol=1e-12)


@pytest.mark.parametrize("soft", [False, True])
def test_compose_with_one_style_equals_style(hm_soft, soft):
    V, F = hm_soft.V, hm_soft.F
    rng = np.random.default_rng(4)
    styled = StyledMesh(V + 0.01 * rng.normal(size=V.shape), F, Look(vertex_colors=rng.random((len(V), 3))))
    base = StyledHighlightedMesh(V, F, hm_soft.p, None, Look(vertex_colors=rng.random((len(V), 3))))
    a, b = style(base, styled, soft=soft), compose(base, [styled], [hm_soft.p], soft=soft)
    np.testing.assert_array_equal(a.V, b.V)
    np.testing.assert_array_equal(a.look.vertex_colors, b.look.vertex_colors)


def test_labels_in_a_shared_atlas_pick_each_faces_style_texel_by_texel():
    V, F, uv, T = torus(24, 12)
    textures = [noise_texture(96, 10 + k) for k in range(2)]
    styles = [StyledMesh(V, F, Look(texture=t, uv=uv, uv_faces=T)) for t in textures]
    labels = (np.arange(len(F)) % 288 >= 144).astype(np.int64)    # first half of each triangle set vs second
    out = compose(StyledHighlightedMesh(V, F, np.zeros(len(V), np.float32)), styles, labels)
    assert out.look.kind == "texture"
    # a texel inside a face of label k has style k's value: check every face's centroid texel
    centre = uv[T].mean(axis=1)
    rows, cols = ((1 - centre[:, 1]) * 96).astype(int), (centre[:, 0] * 96).astype(int)
    for k in range(2):
        pick = labels == k
        np.testing.assert_array_equal(out.look.texture[rows[pick], cols[pick]], textures[k][rows[pick], cols[pick]])


def test_count_mismatches_and_bad_labels(bumpy, three_styles):
    V, F = bumpy
    hm = HighlightedMesh(V, F, np.zeros(len(V), np.float32))
    with pytest.raises(InputError, match="3 styles but 2 regions"):
        compose(hm, three_styles, [np.zeros(len(V)), np.ones(len(V))])
    with pytest.raises(InputError, match="2 styles but the labels have 3 classes"):
        compose(hm, three_styles[:2], _face_labels(V, F))
    with pytest.raises(InputError, match="labels of another mesh"):
        compose(hm, three_styles, np.zeros(len(F) + 1, np.int64))


def _segment_folder(folder, labels, names, n_vertices):
    """An hl-segment output as data: labels.npy + labels.json (segmentation/export.py's format)."""
    folder.mkdir()
    np.save(folder / "labels.npy", labels.astype(np.int64))
    (folder / "labels.json").write_text(json.dumps({"format": "hl.segmentation", "version": 1,
                                                    "n_vertices": n_vertices, "n_faces": len(labels),
                                                    "labels": {str(k): n for k, n in enumerate(names)}}))
    return folder


def test_load_labels_drops_none_and_checks_the_mesh(bumpy, tmp_path):
    V, F = bumpy
    raw = _face_labels(V, F)
    seg = _segment_folder(tmp_path / "seg", raw, ["none", "head", "legs"], len(V))
    labels, names = load_labels(seg, len(V), len(F))
    assert names == ["head", "legs"]
    np.testing.assert_array_equal(labels, raw - 1)
    np.testing.assert_array_equal(load_labels(seg / "labels.npy", len(V), len(F))[0], raw - 1)
    with pytest.raises(InputError, match="labels of another mesh"):
        load_labels(seg, len(V) + 5, len(F) + 10)
    with pytest.raises(InputError, match="not an hl-segment output"):
        load_labels(tmp_path, len(V), len(F))
