"""The field budget: anchors spread over the surface, and the pixel gather they give."""

import numpy as np
import torch

from hl.anchors import build_anchors
from hl.config import RenderConfig
from hl.field import FieldMLP
from hl.raster import Rasterizer
from hl.shading import Shader, anchor_values_to_pixels, vertex_values_to_pixels
from hl.views import make_view


def fine_sphere():
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=5)  # 10242 vertices
    return np.asarray(m.vertices), np.asarray(m.faces)


def test_small_meshes_use_the_vertices_themselves(sphere):
    V, F = sphere
    anchors = build_anchors(V, F, budget=4096)
    assert anchors.exact and np.array_equal(anchors.points, V.astype(np.float32))
    assert build_anchors(V, F, budget=None).exact


def test_anchor_budget_is_respected_and_anchors_cover_the_surface():
    V, F = fine_sphere()
    anchors = build_anchors(V, F, budget=1000)
    assert not anchors.exact
    assert 700 <= len(anchors.points) <= 1000
    # anchors are mesh vertices, and every vertex has an anchor within ~2 voxel sizes
    from scipy.spatial import cKDTree

    assert cKDTree(V).query(anchors.points)[0].max() < 1e-6
    assert cKDTree(anchors.points).query(V)[0].max() < 2 * anchors.spacing


def test_anchor_gather_matches_exact_interpolation_of_a_smooth_field():
    V, F = fine_sphere()
    torch.manual_seed(0)
    mlp = FieldMLP(64, 2)
    render = RenderConfig(resolution=96)
    anchors = build_anchors(V, F, budget=2048)
    raster = Rasterizer(V, F)
    device = torch.device("cpu")
    views = [make_view(raster, anchors, (a, 0.2), render, device) for a in (0.0, 2.0, 4.0)]
    with torch.no_grad():
        at_anchors = mlp(torch.as_tensor(anchors.points))
        at_vertices = mlp(torch.as_tensor(V, dtype=torch.float32))
        union = torch.arange(len(anchors.points))
        approx = anchor_values_to_pixels(views, at_anchors, union, len(anchors.points))
        exact = vertex_values_to_pixels(views, at_vertices, torch.as_tensor(F))
    diff = torch.cat([(a - e).abs() for a, e in zip(approx, exact)])
    assert diff.mean() < 0.02
    # and a field that is not smooth at the anchor scale is not reproduced: the check has teeth
    rough = torch.as_tensor((np.sin(40 * V[:, 0]) > 0).astype(np.float32))
    rough_anchors = torch.as_tensor((np.sin(40 * anchors.points[:, 0]) > 0).astype(np.float32))
    with torch.no_grad():
        a = anchor_values_to_pixels(views, rough_anchors, union, len(anchors.points))
        e = vertex_values_to_pixels(views, rough, torch.as_tensor(F))
    assert torch.cat([(x - y).abs() for x, y in zip(a, e)]).mean() > 0.05


def test_supersampling_antialiases_edges(sphere):
    V, F = sphere
    device = torch.device("cpu")
    images = {}
    for s in (1, 2):
        render = RenderConfig(resolution=64, supersample=s)
        anchors = build_anchors(V * 0.9, F, None)
        view = make_view(Rasterizer(V * 0.9, F), anchors, (0.3, 0.1), render, device)
        p = torch.zeros(len(view.pixels))
        images[s] = Shader(render, device).compose([p], [view])
    assert images[1].shape == images[2].shape == (1, 3, 64, 64)
    levels = lambda im: len(torch.unique(im[0, 0].round(decimals=3)))  # noqa: E731
    assert levels(images[2]) > levels(images[1])  # edge pixels get intermediate values


def test_voxel_keys_name_the_same_cells_in_the_same_order_as_unique_rows():
    from hl.anchors import voxel_keys

    P = np.random.default_rng(0).uniform(-1.0, 1.0, size=(5000, 3))
    for cell in (0.5, 0.05, 1e-3):
        rows, row_inverse = np.unique(np.floor(P / cell).astype(np.int64), axis=0, return_inverse=True)
        keys, key_inverse = np.unique(voxel_keys(P, cell), return_inverse=True)
        assert len(keys) == len(rows)
        np.testing.assert_array_equal(key_inverse.ravel(), row_inverse.ravel())
    spread = np.array([[0.0, 0.0, 0.0], [1e7, 1e7, 1e7], [1e7, 0.0, 1e7]])  # too many cells for one int64
    _, inverse = np.unique(voxel_keys(spread, 1e-3), return_inverse=True)
    assert inverse.ravel().tolist() == [0, 2, 1]
