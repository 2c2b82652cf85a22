"""Where tensors live: the optimisation's state on the configured device, CPU-only draws, moves on load/resume.

The tests that take the ``device`` fixture run on CPU by default and on a GPU with ``--device cuda``
(or ``HL_TEST_DEVICE=cuda``; ``benchmarks/gpu_check.sh`` does that). The ``meta`` tests run the
differentiable path on tensors without data: any CPU tensor that slipped into device work (a
factory call without ``device=``, a constant made on the CPU) raises there as it would on CUDA.
"""

import numpy as np
import pytest
import torch
import trimesh

import hl
from hl.anchors import build_anchors
from hl.augment import augment_batch, to_clip_input
from hl.config import AugmentConfig, RenderConfig
from hl.field import FieldMLP, HighlightField
from hl.guidance import TargetGuidance
from hl.normalize import Normalizer
from hl.raster import Rasterizer
from hl.shading import Shader, anchor_values_to_pixels, vertex_values_to_pixels
from hl.views import make_view

META = torch.device("meta")


def same_device(tensor: torch.Tensor, device: torch.device) -> bool:
    return tensor.device.type == device.type and (device.index is None or tensor.device.index == device.index)


@pytest.fixture(scope="module")
def ball():
    m = trimesh.creation.icosphere(subdivisions=2)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def target_of(V):
    return (V[:, 1] > 0.3).astype(np.float32)


def config_on(device, iterations=3, budget=2048):
    config = hl.preset("paper", object="ball", region="top", device=str(device))
    config.optim.iterations, config.optim.seed, config.views.bank_size = iterations, 1, 6
    config.views.primary_view, config.render.resolution = (0.0, 0.2), 64
    config.optim.field_budget = budget
    return config


@pytest.mark.parametrize("budget", [2048, 64])  # exact vertex anchors, and real anchors read by their 4 nearest
def test_the_optimisation_state_lives_on_the_device(ball, device, budget):
    V, F = ball
    h = hl.Highlighter((V, F), config_on(device, budget=budget), TargetGuidance(target_of(V)), progress=False)
    h.build_bank()
    mlp, optimizer, generator = h.new_state()
    loss, similarity = h.step(mlp, optimizer, generator)
    assert np.isfinite(loss) and isinstance(similarity, float)
    assert generator.device.type == "cpu"  # the draws (views, augmentation) come from a CPU generator
    for t in (h.anchor_points, h.F_device, h.shader.base, h.shader.highlight, h.shader.background,
              h.guidance.target_values):
        assert same_device(t, device)
    for view in h.bank.views:
        for t in (view.pixels, view.shade, view.anchors, view.ids, view.weight):
            assert same_device(t, device)
        if view.fid is not None:
            assert same_device(view.fid, device) and same_device(view.bary, device)
    for p in mlp.parameters():
        assert same_device(p, device) and same_device(p.grad, device)
        state = optimizer.state[p]
        assert same_device(state["exp_avg"], device) and same_device(state["exp_avg_sq"], device)
        assert state["step"].device.type == "cpu"  # what torch's non-fused Adam expects


def test_same_seed_same_field_on_the_device_and_close_to_cpu(ball, device):
    V, F = ball
    runs = [hl.highlight((V, F), config=config_on(device), guidance=TargetGuidance(target_of(V)), progress=False)
            for _ in range(2)]
    if device.type == "cpu":
        assert np.array_equal(runs[0].probabilities, runs[1].probabilities)
    else:  # CUDA's atomic adds may sum in another order: close, not necessarily the same bits
        assert np.allclose(runs[0].probabilities, runs[1].probabilities, atol=1e-5)
        cpu = hl.highlight((V, F), config=config_on("cpu"), guidance=TargetGuidance(target_of(V)), progress=False)
        assert np.allclose(runs[0].probabilities, cpu.probabilities, atol=1e-4)
    assert not np.allclose(runs[0].probabilities, runs[0].snapshots[0][1])  # it did optimise


def test_a_resumed_run_continues_on_the_device(ball, device, tmp_path):
    V, F = ball

    steps = []

    class Counting(TargetGuidance):
        def loss(self, images, views, generator):
            steps.append(1)
            return super().loss(images, views, generator)

    def run(iterations, resume=False):
        h = hl.Highlighter((V, F), config_on(device, iterations), Counting(target_of(V)), progress=False)
        return h.run(tmp_path, resume=resume)  # the checkpoint (field, Adam's moments, the draws) is read back here

    straight = run(4).probabilities
    run(2)
    steps.clear()
    resumed = run(4, resume=True)
    assert resumed.iterations_done == 4 and len(steps) == 2  # it went on from iteration 2
    if device.type == "cpu":
        assert np.array_equal(resumed.probabilities, straight)
    else:
        assert np.allclose(resumed.probabilities, straight, atol=1e-5)


@pytest.mark.parametrize("precision", ["fp32", "bf16", "fp16"])
def test_clip_guidance_steps_on_the_device_in_each_precision(ball, device, precision):
    V, F = ball
    config = config_on(device)
    config.clip, config.precision = "hl-tiny:random", precision
    h = hl.Highlighter((V, F), config, progress=False)
    clip = h.guidance.clip
    assert same_device(clip.mean, device) and same_device(h.guidance.text, device)
    assert h.guidance.text.dtype == torch.float32
    h.build_bank()
    mlp, optimizer, generator = h.new_state()
    before = [p.detach().clone() for p in mlp.parameters()]
    loss, _ = h.step(mlp, optimizer, generator)
    assert np.isfinite(loss)
    assert any(not torch.equal(a, b) for a, b in zip(before, mlp.parameters()))  # the CLIP gradient reached the field
    if precision != "fp32":
        tower = clip._reduced[precision]
        assert tower.transformer.resblocks[0].mlp.c_fc.weight.dtype == {"bf16": torch.bfloat16,
                                                                         "fp16": torch.float16}[precision]
        assert tower.transformer.resblocks[0].attn.use_sdpa == (device.type == "cuda")


def test_a_saved_field_loads_and_queries_on_the_device(ball, device, tmp_path):
    V, _ = ball
    torch.manual_seed(0)
    field = HighlightField(FieldMLP(32, 1).eval(), Normalizer.fit(V), {"prompt": "x"})
    expected = field.query(V)
    field.save(tmp_path / "f")
    loaded = HighlightField.load(tmp_path / "f", device=device)
    assert all(same_device(p, device) for p in loaded.mlp.parameters())
    got = loaded.query(V)
    assert got.dtype == np.float32 and got.shape == (len(V),)
    assert np.allclose(got, expected, atol=1e-6)


# -- no CPU tensor mixes into device work (meta tensors: shapes and devices, no data) -------------

@pytest.fixture(scope="module")
def meta_views(ball):
    V, F = ball
    render = RenderConfig(resolution=32)
    anchors = build_anchors(V, F, None)
    views = [make_view(Rasterizer(V, F, "torch"), anchors, a, render, META) for a in ((0.0, 0.1), (1.5, -0.3))]
    return render, anchors, views


def test_views_are_built_on_the_device(meta_views):
    _, _, views = meta_views
    for view in views:
        assert all(t.device == META for t in (view.pixels, view.shade, view.anchors, view.ids, view.weight))


def test_the_differentiable_path_makes_no_cpu_tensor(meta_views, ball):
    render, anchors, views = meta_views
    mlp = FieldMLP(16, 1).to(META)
    points = torch.as_tensor(anchors.points, device=META)
    union = torch.arange(len(points), device=META)
    pixel_p = anchor_values_to_pixels(views, mlp(points[union]), union, len(points))
    images = Shader(render, META).compose(pixel_p, views)
    augmented = augment_batch(images, AugmentConfig(probability=1.0, n_augments=2), torch.Generator().manual_seed(0))
    clip_input = to_clip_input(augmented, 48, torch.zeros(3, device=META), torch.ones(3, device=META))
    assert clip_input.device == META and clip_input.shape == (4, 3, 48, 48)
    clip_input.sum().backward()
    assert all(p.grad.device == META for p in mlp.parameters())
    # the target renderer of TargetGuidance too
    F = torch.as_tensor(ball[1], device=META)
    target = Shader(render, META).compose(vertex_values_to_pixels(views, torch.zeros(len(ball[0]), device=META), F),
                                          views)
    assert target.device == META
