"""--precision: what auto picks, what runs in reduced precision (and what never does), determinism, resume."""

import json
import logging
import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import trimesh

import hl
from hl import clip_model
from hl.clip_model import load_clip, resolve_precision
from hl.config import AugmentConfig, config_from_dict, config_to_dict
from hl.errors import InputError
from hl.guidance import ClipGuidance

CPU = torch.device("cpu")


# -- what auto picks ----------------------------------------------------------------------------

@pytest.mark.parametrize("caps, has", [
    ({"amx_bf16": True, "amx_tile": True, "avx512_bf16": True}, True),
    ({"avx512_bf16": True, "avx512_f": True}, True),  # fast on an AMD EPYC, slow on a Xeon: measured
    ({"amx_bf16": True}, False),  # no tiles, no AVX512-BF16
    ({"avx2": True}, False),
    ({"architecture": "arm64", "bf16": True}, False),  # not measured: fp32 unless asked
])
def test_bf16_instructions_are_amx_or_avx512_bf16(caps, has):
    assert clip_model.cpu_has_bf16_instructions(caps) is has


def _never_measured():
    raise AssertionError("a CPU without bf16 instructions needs no probe")


def test_the_verdict_follows_the_probe_on_cpus_with_bf16_instructions():
    caps = {"avx512_bf16": True}
    fast, why = clip_model.cpu_bf16_verdict(caps, lambda: 3.96)
    assert fast and "4.0x" in why
    fast, why = clip_model.cpu_bf16_verdict(caps, lambda: 0.82)
    assert not fast and "only 0.8x" in why
    assert clip_model.cpu_bf16_verdict(caps, lambda: clip_model.CPU_BF16_MIN_SPEEDUP)[0]
    assert not clip_model.cpu_bf16_verdict(caps, lambda: clip_model.CPU_BF16_MIN_SPEEDUP - 0.01)[0]
    fast, why = clip_model.cpu_bf16_verdict({"avx2": True}, _never_measured)
    assert not fast and "no bf16 instructions" in why


def test_auto_on_cpu_follows_the_measurement(monkeypatch, caplog):
    monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: {"avx512_bf16": True})
    monkeypatch.setattr(clip_model, "cpu_bf16_speedup", lambda: 3.9)
    precision, why = resolve_precision("auto", CPU)
    assert precision == "bf16" and "3.9x as fast" in why
    monkeypatch.setattr(clip_model, "cpu_bf16_speedup", lambda: 0.8)
    precision, why = resolve_precision("auto", CPU)
    assert precision == "fp32" and "only 0.8x" in why
    with caplog.at_level(logging.WARNING, logger="hl"):
        assert resolve_precision("bf16", CPU)[0] == "bf16"  # explicit choices stand, with a warning
    assert "fp32 is faster here" in caplog.text
    monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: {"avx2": True})
    monkeypatch.setattr(clip_model, "cpu_bf16_speedup", _never_measured)
    assert resolve_precision("auto", CPU)[0] == "fp32"
    assert resolve_precision("fp16", CPU)[0] == "fp16"


def test_the_probe_finds_bf16_slow_where_onednn_may_not_use_bf16_instructions():
    # oneDNN reads its instruction-set limit once, at start-up: a fresh process
    code = "from hl.clip_model import cpu_bf16_speedup; print(cpu_bf16_speedup())"
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "ONEDNN_MAX_CPU_ISA": "AVX2"},
                         capture_output=True, text=True, check=True)
    speedup = float(out.stdout.strip().splitlines()[-1])
    assert 0 < speedup < clip_model.CPU_BF16_MIN_SPEEDUP


def _fake_gpu(monkeypatch, major: int, bf16_at_all: bool):
    monkeypatch.setattr(torch.version, "hip", None)
    monkeypatch.setattr(torch.cuda, "get_device_properties", lambda device: SimpleNamespace(major=major))
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda device=None: f"GPU sm_{major}0")
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: bf16_at_all)


def test_auto_on_cuda_prefers_native_bf16_then_fp16(monkeypatch):
    cuda = torch.device("cuda")
    _fake_gpu(monkeypatch, major=9, bf16_at_all=True)
    assert resolve_precision("auto", cuda)[0] == "bf16"
    _fake_gpu(monkeypatch, major=7, bf16_at_all=False)
    assert resolve_precision("auto", cuda)[0] == "fp16"
    assert resolve_precision("fp32", cuda)[0] == "fp32"
    with pytest.raises(InputError, match="cannot compute in bf16"):
        resolve_precision("bf16", cuda)


# -- what runs in reduced precision -------------------------------------------------------------

@pytest.fixture(scope="module")
def clips():
    return {p: load_clip("hl-tiny:random", "cpu", p) for p in ("fp32", "bf16", "fp16")}


@pytest.fixture(scope="module")
def images():
    g = torch.Generator().manual_seed(0)
    return torch.rand(3, 3, 224, 224, generator=g)


def test_image_encoder_runs_reduced_but_close(clips, images):
    reference = clips["fp32"].encode_images(images)
    for precision in ("bf16", "fp16"):
        emb = clips[precision].encode_images(images)
        assert emb.dtype == torch.float32
        assert not torch.equal(emb, reference)  # autocast really ran
        assert torch.nn.functional.cosine_similarity(emb, reference).min() > 0.99
        assert torch.equal(clips[precision].encode_images(images, "fp32"), reference)


@pytest.mark.parametrize("device_type", ["cpu", "cuda"])  # the CUDA layout keeps the fused attention
def test_reduced_tower_computes_what_plain_autocast_computes(clips, images, device_type):
    model = clips["fp32"].model
    with torch.autocast("cpu", dtype=torch.bfloat16):
        plain = model.encode_image(images).float()  # open_clip's tower, fp32 weights, fused attention
        reduced = clip_model.reduced_image_encoder(model.visual, torch.bfloat16, device_type)
        fast = reduced(images).float()
    assert torch.nn.functional.cosine_similarity(fast, plain).min() > 0.999
    block = reduced.transformer.resblocks[0]
    assert block.mlp.c_fc.weight.dtype == torch.bfloat16 and block.attn.use_sdpa == (device_type == "cuda")
    assert model.visual.transformer.resblocks[0].mlp.c_fc.weight.dtype == torch.float32  # the fp32 model is kept


def test_patch_embedding_is_the_convolution(clips, images):
    conv = clips["fp32"].model.visual.conv1
    with torch.no_grad():
        assert torch.allclose(clip_model._PatchEmbedding(conv)(images), conv(images), atol=1e-5)


def test_text_embedding_and_view_scores_stay_fp32(clips, images):
    augment = AugmentConfig()
    reference = ClipGuidance(clips["fp32"], "a ball with a hat", augment)
    for precision in ("bf16", "fp16"):
        guidance = ClipGuidance(clips[precision], "a ball with a hat", augment)
        assert torch.equal(guidance.text, reference.text)
        assert np.array_equal(guidance.score_views(images), reference.score_views(images))


def _pixel_gradient(clip, images, text):
    x = images.clone().requires_grad_(True)
    mean = clip.encode_images(x).mean(0)
    (-(mean / mean.norm()) @ text).backward()
    return x.grad


def test_fp16_gradients_come_back_unscaled(clips, images):
    text = clips["fp32"].encode_text("a ball with a hat")
    reference = _pixel_gradient(clips["fp32"], images, text)
    grad = _pixel_gradient(clips["fp16"], images, text)
    assert torch.isfinite(grad).all()
    assert torch.nn.functional.cosine_similarity(grad.flatten(), reference.flatten(), dim=0) > 0.99
    assert 0.9 < float(grad.norm() / reference.norm()) < 1.1  # the scale is divided out again


def test_fp16_overflow_drops_the_gradient_and_halves_the_scale(images, caplog):
    clip = load_clip("hl-tiny:random", "cpu", "fp16")
    clip._fp16_scale.scale = 1e38  # fp16 overflows at 65504
    text = clip.encode_text("a ball with a hat")
    with caplog.at_level(logging.WARNING, logger="hl"):
        grad = _pixel_gradient(clip, images, text)
    assert torch.equal(grad, torch.zeros_like(grad))
    assert clip._fp16_scale.scale == 5e37 and "overflow" in caplog.text
    clip._fp16_scale.scale = clip_model.FP16_GRAD_SCALE
    assert torch.isfinite(_pixel_gradient(clip, images, text)).all()
    assert _pixel_gradient(clip, images, text).abs().sum() > 0


# -- runs: determinism, the recorded precision, resume ------------------------------------------

@pytest.fixture(scope="module")
def ball(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "ball.obj"
    trimesh.creation.icosphere(subdivisions=2).export(path)
    return path


def _config(precision: str, iterations: int = 4):
    config = hl.preset("paper", object="ball", region="top", clip="hl-tiny:random", precision=precision)
    config.optim.iterations, config.optim.seed, config.views.bank_size = iterations, 3, 16
    return config


@pytest.fixture(scope="module")
def straight(ball, tmp_path_factory):
    """4 uninterrupted iterations per precision, each run twice: (first, second) probabilities."""
    out = {}
    for precision in ("fp32", "bf16", "fp16"):
        runs = [hl.highlight(ball, config=_config(precision), progress=False).probabilities for _ in range(2)]
        out[precision] = tuple(runs)
    return out


def test_same_seed_same_probabilities_per_precision(straight):
    for first, second in straight.values():
        assert np.array_equal(first, second)
    assert not np.array_equal(straight["fp32"][0], straight["bf16"][0])
    assert not np.array_equal(straight["fp32"][0], straight["fp16"][0])


def test_config_records_the_resolved_precision(ball, tmp_path):
    hl.highlight(ball, config=_config("auto", iterations=1), run_dir=tmp_path / "run", progress=False)
    recorded = json.loads((tmp_path / "run" / "config.json").read_text())["precision"]
    assert recorded == resolve_precision("auto", CPU)[0] and recorded != "auto"


@pytest.mark.parametrize("precision", ["bf16", "fp16"])
def test_resume_keeps_the_runs_precision(ball, tmp_path, straight, precision):
    run = tmp_path / "run"
    hl.highlight(ball, config=_config(precision, iterations=2), run_dir=run, progress=False)
    resumed = hl.resume(run, progress=False, iterations=4)
    assert np.array_equal(resumed.probabilities, straight[precision][0])
    assert resumed.config.precision == precision


def test_a_config_from_before_precision_resumes_in_fp32(ball, tmp_path, straight):
    run = tmp_path / "run"
    hl.highlight(ball, config=_config("fp32", iterations=2), run_dir=run, progress=False)
    data = json.loads((run / "config.json").read_text())
    del data["precision"]
    (run / "config.json").write_text(json.dumps(data))
    resumed = hl.resume(run, progress=False, iterations=4)
    assert resumed.config.precision == "fp32"
    assert np.array_equal(resumed.probabilities, straight["fp32"][0])


def test_config_round_trip_keeps_an_explicit_precision():
    config = _config("fp16")
    assert config_from_dict(config_to_dict(config)).precision == "fp16"
    with pytest.raises(InputError, match="precision must be one of"):
        config_from_dict({**config_to_dict(config), "precision": "int8"}).validate()
