"""CLIP loading: random weights, checkpoints written here, and the offline failure."""

import os
import subprocess
import sys

import pytest
import torch

from hl.clip_model import load_clip
from hl.errors import InputError


@pytest.fixture(scope="module")
def tiny():
    return load_clip("hl-tiny:random")


def _embeddings(clip):
    torch.manual_seed(0)
    images = torch.rand(2, 3, clip.image_size, clip.image_size)
    with torch.no_grad():
        return clip.encode_images(images), clip.encode_text("a dog with a hat")


def test_random_weights_are_the_same_in_every_load(tiny):
    again = load_clip("hl-tiny:random")
    for a, b in zip(_embeddings(tiny), _embeddings(again)):
        assert torch.equal(a, b)


def test_open_clip_style_checkpoint_gives_identical_embeddings(tiny, tmp_path):
    # an open_clip training checkpoint: {"state_dict": {"module.<name>": tensor}, "epoch": ...}
    state = {f"module.{k}": v for k, v in tiny.model.state_dict().items()}
    path = tmp_path / "epoch_3.pt"
    torch.save({"epoch": 3, "state_dict": state}, path)
    loaded = load_clip(f"hl-tiny:{path}")
    for a, b in zip(_embeddings(tiny), _embeddings(loaded)):
        assert torch.equal(a, b)


def test_openai_style_checkpoint_gives_identical_embeddings(tmp_path):
    import open_clip

    from hl.clip_model import _register_shipped_configs

    _register_shipped_configs()
    torch.manual_seed(5)
    source = open_clip.create_model("hl-tiny", pretrained=None, force_quick_gelu=True).eval()
    state = dict(source.state_dict())
    # the OpenAI files carry these three bookkeeping entries and use QuickGELU
    state.update(input_resolution=torch.tensor(224), context_length=torch.tensor(77), vocab_size=torch.tensor(49408))
    path = tmp_path / "openai.pt"
    torch.save(state, path)
    loaded = load_clip(f"hl-tiny:{path}")
    images = torch.rand(2, 3, 224, 224)
    with torch.no_grad():
        expected = source.encode_image(images)
        got = loaded.model.encode_image(images)
    assert torch.equal(expected, got)


def test_safetensors_checkpoint(tiny, tmp_path):
    from safetensors.torch import save_file

    path = tmp_path / "w.safetensors"
    save_file({k: v.contiguous() for k, v in tiny.model.state_dict().items()}, str(path))
    loaded = load_clip(f"hl-tiny:{path}")
    assert torch.equal(_embeddings(tiny)[0], _embeddings(loaded)[0])


def test_wrong_architecture_and_unknown_names(tiny, tmp_path):
    path = tmp_path / "w.pt"
    torch.save(tiny.model.state_dict(), path)
    with pytest.raises(InputError, match="does not match"):
        load_clip(f"RN50:{path}")
    with pytest.raises(InputError, match="unknown CLIP architecture"):
        load_clip("ViT-Q-99:openai")
    with pytest.raises(InputError, match="no pretrained weights 'nonsense'"):
        load_clip("ViT-B-32:nonsense")


def test_unreachable_weights_stop_with_one_line(tmp_path):
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_HOME=str(tmp_path / "hf"))
    mesh = tmp_path / "m.obj"
    import trimesh

    trimesh.creation.icosphere(2).export(mesh)
    out = subprocess.run([sys.executable, "-m", "hl.cli", "highlight", str(mesh), "--object", "ball", "--region",
                          "top", "--clip", "ViT-B-32:openai", "--iterations", "1", "-o", str(tmp_path / "run")],
                         capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 2
    errors = [ln for ln in out.stderr.splitlines() if "error" in ln]
    assert len(errors) == 1 and "could not fetch CLIP weights 'ViT-B-32:openai'" in errors[0]
    assert "HL_CLIP_CHECKPOINT" in errors[0] and "Traceback" not in out.stderr
