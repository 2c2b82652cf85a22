"""StyleTargetGuidance and the recovery benchmark's metric line up with the fit's renders.

A fit that sits exactly at the target must see the target's images bit for
bit (loss 0), and the benchmark's held-out metric must score it as perfect:
a units or frame mismatch between the target, the fit and the metric (mesh
units vs the unit-sphere frame, the up-axis rotation, the view set) would
show here as a non-zero loss or a finite PSNR.
"""

import importlib.util
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import trimesh

import hl
from hl.stylize.render import vertex_normals
from hl.stylize.stylizer import Stylizer

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_stylize.py"


@pytest.fixture(scope="module")
def blob():
    """A mesh far from the unit sphere (scale 3, off centre, z up), so the frame's scale and rotation matter."""
    m = trimesh.creation.icosphere(subdivisions=3)
    V = np.asarray(m.vertices) * [3.0, 2.1, 1.5] + [10.0, -4.0, 2.0]
    F = np.asarray(m.faces, np.int64)
    rng = np.random.default_rng(3)
    colors = rng.random((len(V), 3)).astype(np.float32)
    bumps = np.exp(-((V[:, 0] - 12.0) ** 2) / 0.5)  # a ridge on one side, in mesh units up to 0.15
    return V, F, colors, 0.15 * bumps


def _config():
    config = hl.style_preset("fast", prompt="target", up="z", threads=1)
    config.render.resolution, config.views.primary_view = 64, (0.4, 0.2)
    return config


def _renders(stylizer, colors, d_unit, angles):
    """The fit's coloured and gray renders with per-vertex ``colors`` and ``d_unit`` (unit frame), and its hits."""
    d = torch.as_tensor(d_unit, dtype=torch.float32)
    stylizer.renderer.build_scene(d.numpy())
    hits = stylizer.renderer.cast(angles)
    with torch.no_grad():
        colored, gray = stylizer.renderer.images(hits, d, torch.as_tensor(colors), True)
    return colored, gray, hits


@pytest.mark.parametrize("form", ["displacement", "positions"])
def test_a_fit_at_the_target_renders_the_target_exactly(blob, form):
    V, F, colors, d = blob
    N = vertex_normals(V, F)
    guidance = (hl.StyleTargetGuidance(colors, d) if form == "displacement"
                else hl.StyleTargetGuidance(colors, positions=V + d[:, None] * N))
    s = Stylizer((V, F), _config(), guidance, progress="none")
    angles = s.draw_views(torch.Generator().manual_seed(0))
    d_unit = (d * s.normalizer.scale).astype(np.float32)  # what the field outputs at the truth
    colored, gray, hits = _renders(s, colors, d_unit, angles)
    target_colored, target_gray, _ = guidance.target_images(hits)
    assert torch.equal(colored, target_colored) and torch.equal(gray, target_gray)
    assert float(guidance.loss(colored, gray, hits, None)[0]) == 0.0
    # and the test can fail: the displacement left in mesh units, or none, is not the target
    for wrong in (d.astype(np.float32), np.zeros_like(d_unit)):
        colored, gray, hits = _renders(s, colors, wrong, angles)
        assert float(guidance.loss(colored, gray, hits, None)[0]) > 1e-5


def test_same_face_loss_is_zero_at_the_target_and_counts_only_shared_faces(blob):
    V, F, colors, d = blob
    guidance = hl.StyleTargetGuidance(colors, d, same_face=True)
    s = Stylizer((V, F), _config(), guidance, progress="none")
    angles = s.draw_views(torch.Generator().manual_seed(1))
    d_unit = (d * s.normalizer.scale).astype(np.float32)
    colored, gray, hits = _renders(s, colors, d_unit, angles)
    assert float(guidance.loss(colored, gray, hits, None)[0]) == 0.0
    target_hits = guidance.target_images(hits)[2]
    assert torch.equal(guidance._same_face(hits, target_hits), guidance._covered(hits))  # same geometry: all shared
    _, _, flat = _renders(s, colors, np.zeros_like(d_unit), angles)
    same, both = guidance._same_face(flat, target_hits), guidance._covered(flat) * guidance._covered(target_hits)
    assert torch.all(same <= both) and float(same.sum()) < float(both.sum())  # the ridge changes what some pixels see


def _bench():
    spec = importlib.util.spec_from_file_location("bench_stylize", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_recovery_metric_scores_the_truth_perfect_and_a_flat_fit_worse(blob):
    V, F, colors, d = blob
    bench = _bench()
    config = _config()
    config.views.primary_view = (0.4, 0.2)
    s = Stylizer((V, F), config, hl.StyleTargetGuidance(colors, d), progress="none")

    def result(c, disp):
        return SimpleNamespace(config=s.config, field=SimpleNamespace(normalizer=s.normalizer), mesh=s.mesh,
                               colors=np.asarray(c, np.float32), displacement=np.asarray(disp, np.float32),
                               normals=s.normals)

    truth = bench.heldout_metrics(result(colors, d), colors, d)
    assert truth["PSNR (dB)"] == math.inf and truth["PSNR object (dB)"] == math.inf
    assert truth["colour RMSE"] == 0 and truth["displacement corr"] == pytest.approx(1.0)
    assert truth["normal error (deg, median)"] == pytest.approx(0.0, abs=1e-6)
    flat = bench.heldout_metrics(result(colors, 0.5 * d), colors, d)
    assert math.isfinite(flat["PSNR (dB)"]) and flat["PSNR (dB)"] < 60 and flat["colour RMSE"] == 0
