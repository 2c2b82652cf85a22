"""The displaced-geometry renderer: backends agree, silhouettes move, gradients reach colour and displacement."""

import numpy as np
import pytest
import torch
import trimesh

from hl.raster import available_backends
from hl.stylize.config import StyleRenderConfig
from hl.stylize.render import DisplacedRenderer, vertex_normals

CPU = torch.device("cpu")


@pytest.fixture
def ball():
    m = trimesh.creation.icosphere(subdivisions=3)
    V = np.asarray(m.vertices) * 0.8
    return V, np.asarray(m.faces, np.int64)


def _renderer(ball, backend="auto", resolution=48):
    V, F = ball
    return DisplacedRenderer(V, F, vertex_normals(V, F), StyleRenderConfig(resolution=resolution, backend=backend),
                             CPU)


def test_vertex_normals_of_a_sphere_point_outwards(ball):
    V, F = ball
    N = vertex_normals(V, F)
    assert np.allclose(np.linalg.norm(N, axis=1), 1)
    assert np.min(np.einsum("ij,ij->i", N, V / np.linalg.norm(V, axis=1, keepdims=True))) > 0.99
    lonely = np.vstack([V, [[5.0, 5.0, 5.0]]])  # a vertex on no face is never displaced
    assert np.array_equal(vertex_normals(lonely, F)[-1], np.zeros(3))


@pytest.mark.skipif("embree" not in available_backends(), reason="embreex not installed")
def test_embree_and_the_torch_reference_agree(ball):
    rng = np.random.default_rng(0)
    d = (0.05 * rng.random(len(ball[0]))).astype(np.float32)
    colors = torch.as_tensor(rng.random((len(ball[0]), 3)), dtype=torch.float32)
    images = []
    for backend in ("embree", "torch"):
        r = _renderer(ball, backend)
        r.build_scene(d)
        hits = r.cast([(0.3, 0.2), (2.0, -0.4)])
        images.append(r.images(hits, torch.as_tensor(d), colors, gray=True))
    for a, b in zip(images[0], images[1]):
        differs = (a - b).abs().amax(dim=1) > 1e-4
        assert differs.float().mean() < 0.005  # a few pixels on triangle edges may pick the neighbour


def test_silhouette_grows_with_the_displacement(ball):
    covered = []
    for offset in (0.0, 0.1):
        r = _renderer(ball)
        r.build_scene(np.full(len(ball[0]), offset, np.float32))
        covered.append(sum(len(h.pixels) for h in r.cast([(0.0, 0.0)])))
    # radius 0.8 -> 0.9: the disc's area grows by (0.9 / 0.8)^2 (perspective makes it a little more)
    assert covered[1] / covered[0] > 1.2


def test_gradients_reach_colours_and_displacement(ball):
    r = _renderer(ball)
    n = len(ball[0])
    r.build_scene(np.zeros(n, np.float32))
    hits = r.cast([(0.4, 0.3)])
    rng = np.random.default_rng(1)
    d = torch.tensor(0.02 * rng.standard_normal(n), dtype=torch.float32, requires_grad=True)
    colors = torch.full((n, 3), 0.5, requires_grad=True)
    weights = torch.as_tensor(rng.random((1, 3, 48, 48)), dtype=torch.float32)

    def loss(d_):
        colored, gray = r.images(hits, d_, colors, gray=True)
        return (colored * weights).sum() + (gray * weights).sum()

    loss(d).backward()
    seen = torch.unique(torch.cat([h.faces.reshape(-1) for h in hits]))
    unseen = torch.ones(n, dtype=torch.bool)
    unseen[seen] = False
    assert (colors.grad[seen].abs().sum(dim=1) > 0).all() and (colors.grad[unseen] == 0).all()
    assert d.grad[seen].abs().sum() > 0 and (d.grad[unseen] == 0).all()
    # the shading gradient is the derivative of the images (visibility fixed): compare with finite differences
    direction = torch.zeros(n)
    direction[seen[:40]] = 1.0
    h = 1e-3
    with torch.no_grad():
        numeric = (loss(d + h * direction) - loss(d - h * direction)) / (2 * h)
    analytic = (d.grad * direction).sum()
    assert abs(float(numeric - analytic)) < 0.02 * abs(float(analytic)) + 1e-3


def test_gray_renders_ignore_colours_and_background_is_white(ball):
    r = _renderer(ball)
    n = len(ball[0])
    r.build_scene(np.zeros(n, np.float32))
    hits = r.cast([(0.0, 0.0)])
    red = torch.zeros(n, 3)
    red[:, 0] = 1.0
    colored, gray = r.images(hits, torch.zeros(n), red, gray=True)
    flat = gray[0].reshape(3, -1)
    covered = torch.zeros(flat.shape[1], dtype=torch.bool)
    covered[hits[0].pixels] = True
    assert torch.equal(flat[0], flat[1]) and torch.equal(flat[1], flat[2])
    assert (flat[:, ~covered] == 1).all() and (flat[:, covered] < 0.5 + 1e-6).all()
    assert (colored[0, 1].reshape(-1)[covered] == 0).all() and (colored[0, 0].reshape(-1)[covered] > 0.3).all()
