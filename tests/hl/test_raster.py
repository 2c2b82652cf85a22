"""Rasteriser backends agree; shading is differentiable with correct gradients."""

import math

import numpy as np
import pytest
import torch

from hl.anchors import build_anchors
from hl.camera import camera_from_view
from hl.config import RenderConfig
from hl.raster import Rasterizer, available_backends
from hl.shading import Shader, anchor_values_to_pixels
from hl.views import make_view


def lumpy_shape():
    """A non-convex test shape: a sphere with a torus around it, merged (self-occluding)."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.6)
    torus = trimesh.creation.torus(major_radius=0.75, minor_radius=0.15, major_sections=48, minor_sections=16)
    torus.apply_transform(trimesh.transformations.rotation_matrix(0.6, [1, 0, 0]))
    mesh = trimesh.util.concatenate([sphere, torus])
    return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)


@pytest.mark.skipif("embree" not in available_backends(), reason="embreex not installed")
def test_embree_and_torch_agree_on_face_ids():
    V, F = lumpy_shape()
    embree, reference = Rasterizer(V, F, "embree"), Rasterizer(V, F, "torch")
    agree = covered = 0
    for azim, elev in [(0, 0), (1.0, 0.4), (2.5, -0.7), (4.0, 1.2), (5.5, 0.1)]:
        camera = camera_from_view(azim, elev)
        a, b = embree(camera, 128).face_image(), reference(camera, 128).face_image()
        mask = (a >= 0) | (b >= 0)
        agree += int(np.sum(a[mask] == b[mask]))
        covered += int(mask.sum())
    assert covered > 5000
    assert agree / covered >= 0.995


def test_torch_rasteriser_sees_the_front_face():
    """A unit quad in front of a bigger one: the nearer one must win the z-test."""
    V = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0],
                  [-.3, -.3, .5], [.3, -.3, .5], [.3, .3, .5], [-.3, .3, .5]], float) * 0.5
    F = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    g = Rasterizer(V, F, "torch")(camera_from_view(0, 0), 32)
    image = g.face_image()
    assert set(np.unique(image[15:17, 15:17])) <= {2, 3}   # centre: the near quad
    assert set(np.unique(image[3:5, 3:5])) == {-1}          # corners beyond the far quad's projection
    assert np.all(g.bary >= 0) and np.allclose(g.bary.sum(1), 1, atol=1e-5)


def test_shading_gradient_matches_finite_differences():
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=1, radius=0.8)
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    render = RenderConfig(resolution=24)
    anchors = build_anchors(V, F, budget=None)
    raster = Rasterizer(V, F, "torch")
    views = [make_view(raster, anchors, (a, 0.3), render, torch.device("cpu")) for a in (0.0, 2.0)]
    shader = Shader(render, torch.device("cpu"))
    union = torch.unique(torch.cat([v.anchors for v in views]))

    def image(values):
        return shader.compose(anchor_values_to_pixels(views, values, union, len(V)), views)

    values = torch.rand(len(union), dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(image, (values,), eps=1e-6, atol=1e-6)
    # and the image is exactly gray where p = 0, highlighter where p = 1, white off the mesh
    zero = image(torch.zeros(len(union), dtype=torch.float64))[0].reshape(3, -1)
    covered = views[0].pixels.long()
    shade = views[0].shade.double()
    assert torch.allclose(zero[:, covered], shade[None] * torch.tensor(render.base_color, dtype=torch.float64)[:, None])
    off = torch.ones(24 * 24, dtype=torch.bool)
    off[covered] = False
    assert torch.all(zero[:, off] == 1.0)


def test_camera_frame_is_orthonormal_and_looks_at_origin():
    for azim, elev in [(0, 0), (1, 1.5), (2, -1.55), (3, 2.0)]:
        c = camera_from_view(azim, elev, radius=2.0, fov=math.pi / 3)
        frame = np.stack([c.right, c.up, c.forward])
        assert np.allclose(frame @ frame.T, np.eye(3), atol=1e-9)
        assert np.allclose(c.position + 2.0 * c.forward, 0, atol=1e-9)
        # the origin projects to the image centre
        uv, depth = c.project(np.zeros((1, 3)), 100)
        assert np.allclose(uv, 50) and depth[0] > 0
