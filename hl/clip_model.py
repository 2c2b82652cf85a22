"""CLIP models through open_clip: naming, loading, encoding.

``--clip`` names a model in one of these ways:

* ``ARCH:PRETRAINED`` - open_clip architecture and pretrained tag, e.g.
  ``ViT-B-32:openai``; weights come through open_clip's normal download and
  cache on first use;
* ``ARCH:/path/to/checkpoint`` - a local file: an OpenAI-format or open_clip
  state dict (``.pt``/``.bin``, read with ``torch.load(weights_only=True)``),
  ``.safetensors``, or an OpenAI TorchScript archive;
* ``ARCH:random`` - random weights, for timing and tests only (loud warning);
* ``auto`` - ``$HL_CLIP_CHECKPOINT`` when set, else the paper's
  ``ViT-L-14:openai`` on CUDA and ``ViT-B-32:openai`` on CPU.

``hl-tiny`` is a tiny architecture shipped for tests (random weights only).
A model whose weights cannot be had stops with one :class:`InputError` line;
weights are never substituted.

Precision: the weights stay fp32 and the image encoder of the guidance loss
runs under ``torch.autocast`` in bf16 or fp16 when asked (matrix products in
reduced precision, layer norms and softmax in fp32). The text embedding and
the primary-view scores are always computed in fp32. ``auto`` picks bf16 on
CPUs with bf16 instructions (AMX-BF16 or AVX512-BF16) where a short probe
finds bf16 matrix products clearly faster than fp32, bf16 on GPUs with native
bf16 (compute capability 8.0 or newer), fp16 on older GPUs, and fp32
everywhere else; see :func:`resolve_precision`.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import logging
import os
import statistics
import time
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import torch

from .errors import InputError

log = logging.getLogger("hl")

CONFIG_DIR = Path(__file__).parent / "clip_configs"
CHECKPOINT_ENV = "HL_CLIP_CHECKPOINT"
OPENAI_MEAN = (0.48145466, 0.4578275, 0.40821073)
OPENAI_STD = (0.26862954, 0.26130258, 0.27577711)


def resolve_clip_spec(spec: str, device: torch.device) -> str:
    """Turn ``auto`` into a concrete model name."""
    if spec != "auto":
        return spec
    env = os.environ.get(CHECKPOINT_ENV)
    if env:
        return env
    return "ViT-L-14:openai" if device.type == "cuda" else "ViT-B-32:openai"


#: torch dtype of each reduced precision (fp32 runs without autocast).
AUTOCAST_DTYPES = {"bf16": torch.bfloat16, "fp16": torch.float16}
#: Initial gradient scale in fp16 (see :class:`Fp16GradScale`).
FP16_GRAD_SCALE = 2.0 ** 12


#: How much faster bf16 matrix products must be than fp32 in :func:`cpu_bf16_speedup` before ``auto``
#: picks bf16 on a CPU. The CPUs measured sit far from it on either side (0.7x to 4x), so the choice
#: does not flip between runs on one machine.
CPU_BF16_MIN_SPEEDUP = 1.5


def cpu_has_bf16_instructions(capabilities: Mapping) -> bool:
    """Whether a CPU with these ``torch.cpu.get_capabilities()`` has bf16 dot-product instructions.

    AMX-BF16 tiles or AVX512-BF16. Without either, bf16 is converted to fp32 and back around
    every product, always slower than fp32, so there is nothing to measure.
    """
    amx = capabilities.get("amx_bf16", False) and capabilities.get("amx_tile", False)
    return bool(amx or capabilities.get("avx512_bf16", False))


@functools.lru_cache(maxsize=None)
def cpu_bf16_speedup() -> float:
    """fp32 time / bf16 time of a (256, 768) @ (768, 3072) product on this CPU: about 0.1 s, once per process.

    Measured rather than read off the instruction set, because the instructions do not tell:
    with AVX512-BF16 alone, a ViT-B/32 forward+backward of 5 views took 0.54 s in bf16 against
    0.44 s in fp32 on a Xeon, but 0.22 s against 0.82 s on an AMD EPYC; with AMX, 0.14 s
    against 0.44 s (``benchmarks/bench_precision.py speed``; ``bench_highlight.py`` on the EPYC).
    The shape is one of ViT-B/32's MLP products on 5 views, whose speed-up follows the whole
    encoder's. Medians of 5 alternating pairs after a warm-up, at the current torch thread
    count; one pair where bf16 is far slower.
    """
    init_amx = getattr(torch.cpu, "_init_amx", None)
    if init_amx is not None:
        init_amx()  # Linux grants AMX state on request; without it oneDNN falls back to AVX-512
    generator = torch.Generator().manual_seed(0)
    a32 = torch.randn(256, 768, generator=generator)
    b32 = torch.randn(768, 3072, generator=generator)
    a16, b16 = a32.bfloat16(), b32.bfloat16()

    def seconds(a, b):
        start = time.perf_counter()
        torch.mm(a, b)
        return time.perf_counter() - start

    ratios = []
    with torch.no_grad():
        seconds(a32, b32), seconds(a16, b16)  # warm-up: the first bf16 product builds its kernel
        for _ in range(5):
            ratios.append(seconds(a32, b32) / seconds(a16, b16))
            if ratios[0] < CPU_BF16_MIN_SPEEDUP / 4:
                break  # far too slow to matter (emulated bf16: 1 s a product); no need to wait for 5
    return statistics.median(ratios)


def cpu_bf16_verdict(capabilities: Mapping, speedup) -> tuple[bool, str]:
    """Whether bf16 beats fp32 on this CPU, and the phrase that says why.

    Parameters
    ----------
    capabilities : Mapping
        ``torch.cpu.get_capabilities()``.
    speedup : callable
        () -> float, fp32 time / bf16 time (:func:`cpu_bf16_speedup`); called only where the
        CPU has bf16 instructions.
    """
    if not cpu_has_bf16_instructions(capabilities):
        return False, "this CPU has no bf16 instructions (AMX-BF16 or AVX512-BF16), so bf16 is slower than fp32"
    factor = speedup()
    if factor >= CPU_BF16_MIN_SPEEDUP:
        return True, f"bf16 matrix products are {factor:.1f}x as fast as fp32 on this CPU"
    return False, f"bf16 matrix products are only {factor:.1f}x as fast as fp32 on this CPU"


def _cuda_bf16_native(device: torch.device) -> bool:
    return bool(torch.version.hip) or torch.cuda.get_device_properties(device).major >= 8


def resolve_precision(precision: str, device: torch.device) -> tuple[str, str]:
    """The concrete precision of CLIP's image encoder for ``precision`` on ``device``, and why.

    Parameters
    ----------
    precision : {'auto', 'fp32', 'bf16', 'fp16'}
    device : torch.device

    Returns
    -------
    (precision, reason) : (str, str)
        ``precision`` is one of 'fp32', 'bf16', 'fp16'; ``reason`` is a short phrase for the log.

    Raises
    ------
    InputError
        bf16 asked for on a GPU that cannot do it.
    """
    device = torch.device(device)
    if precision == "auto":
        if device.type == "cuda":
            if _cuda_bf16_native(device):
                return "bf16", f"auto: {torch.cuda.get_device_name(device)} has native bf16"
            return "fp16", f"auto: {torch.cuda.get_device_name(device)} has no native bf16, so fp16"
        if device.type == "cpu":
            fast, why = cpu_bf16_verdict(torch.cpu.get_capabilities(), cpu_bf16_speedup)
            return ("bf16" if fast else "fp32"), f"auto: {why}"
        return "fp32", f"auto: reduced precision is not set up for {device.type}"
    if precision == "fp32":
        return "fp32", "as configured"
    if device.type == "cuda" and precision == "bf16" and not _cuda_bf16_native(device):
        if not torch.cuda.is_bf16_supported():
            raise InputError(f"--precision bf16: {torch.cuda.get_device_name(device)} cannot compute in bf16; "
                             f"use --precision fp16 or fp32")
        log.warning("%s has no native bf16: bf16 is emulated and slow here; fp16 is the fast choice",
                    torch.cuda.get_device_name(device))
    if device.type == "cpu":
        caps = torch.cpu.get_capabilities()
        if precision == "bf16":
            fast, why = cpu_bf16_verdict(caps, cpu_bf16_speedup)
            if not fast:
                log.warning("%s: --precision fp32 is faster here", why)
        if precision == "fp16" and not (caps.get("avx512_fp16", False) or caps.get("amx_fp16", False)):
            log.warning("this CPU has no AVX512-FP16: fp16 runs on slow fallback kernels here (use --precision fp32)")
    return precision, "as configured"


class Fp16GradScale:
    """Loss scaling for gradients that pass back through an fp16 encoder.

    The CLIP loss's gradients w.r.t. the input pixels are around 1e-5, near
    fp16's smallest normal number (6e-5), so fp16 loses most of their bits
    (relative error 1.6 % against fp32 on ViT-B/32, 0.15 % with scaling).
    Backward therefore runs on gradients multiplied by ``scale``, which is
    divided out again at the input, in fp32. If that overflowed, the
    iteration's CLIP gradient is dropped (zeros, like a skipped step of
    ``torch.amp.GradScaler``) and the scale halved.
    """

    def __init__(self, scale: float = FP16_GRAD_SCALE):
        self.scale = scale

    def wrap(self, encode, images: torch.Tensor) -> torch.Tensor:
        """``encode(images)`` with its backward run at ``scale`` times the gradient."""
        inside = _ScaleGradient.apply(images, 1.0 / self.scale, self)
        return _ScaleGradient.apply(encode(inside).float(), self.scale, None)

    def overflowed(self) -> None:
        self.scale /= 2
        log.warning("fp16 gradient overflow in CLIP's backward: this iteration's CLIP gradient is dropped and "
                    "the gradient scale lowered to %g", self.scale)


def reduced_image_encoder(visual: torch.nn.Module, dtype: torch.dtype, device_type: str) -> torch.nn.Module:
    """A copy of CLIP's image tower laid out to run fast under ``torch.autocast(dtype)``.

    For open_clip's VisionTransformer (other towers are only copied):

    * matrix weights (Linear, Conv2d, attention projections) are stored in
      ``dtype``: autocast would round them to exactly that on every call
      (the same bits), and the per-call cast cost 15 % of a ViT-B/32 step;
    * on CPU, attention is computed as plain matmuls and a softmax instead of
      the fused kernel, whose bf16 backward is 5 times slower than fp32 on
      CLIP's short token sequences;
    * the patch embedding (a convolution whose kernel equals its stride) is
      the same product written as a matmul over patches; oneDNN's backward
      of that convolution was 12 % of a bf16 step.

    Layer norms, embeddings and the final projection stay fp32, as autocast
    leaves them. Together these took a bf16 ViT-B/32 step of 5 views on CPU
    from 0.26 s (plain autocast) to 0.13 s (fp32: 0.44 s).
    """
    import open_clip.transformer as oc

    reduced = copy.deepcopy(visual)
    if not isinstance(reduced, oc.VisionTransformer):
        return reduced
    for module in reduced.modules():
        if isinstance(module, (torch.nn.Linear, torch.nn.Conv2d)):
            module.to(dtype)
        elif isinstance(module, oc.Attention):
            for name in ("in_proj_weight", "in_proj_bias", "q_proj_weight", "k_proj_weight", "v_proj_weight"):
                weight = getattr(module, name)
                if weight is not None:
                    weight.data = weight.data.to(dtype)
            if device_type == "cpu":
                module.use_sdpa = False
    conv = reduced.conv1
    if conv.kernel_size == conv.stride and conv.padding == (0, 0) and conv.dilation == (1, 1) and conv.groups == 1:
        reduced.conv1 = _PatchEmbedding(conv)
    return reduced


class _PatchEmbedding(torch.nn.Module):
    """``Conv2d(kernel_size=p, stride=p)`` as a matmul over the image's p x p patches (same output layout)."""

    def __init__(self, conv: torch.nn.Conv2d):
        super().__init__()
        self.p = conv.kernel_size[0]
        self.weight = torch.nn.Parameter(conv.weight.detach().flatten(1), requires_grad=False)  # (D, 3 p p)
        self.bias = conv.bias

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        p = self.p
        patches = x.reshape(b, c, h // p, p, w // p, p).permute(0, 2, 4, 1, 3, 5).reshape(b, -1, c * p * p)
        out = torch.nn.functional.linear(patches, self.weight, self.bias)  # (B, h/p * w/p, D)
        return out.transpose(1, 2).reshape(b, -1, h // p, w // p)


class _ScaleGradient(torch.autograd.Function):
    """Identity forward; backward multiplies the gradient by ``factor`` (zeros it if not finite and ``guard``)."""

    @staticmethod
    def forward(ctx, x, factor, guard):
        ctx.factor, ctx.guard = factor, guard
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad):
        grad = grad * ctx.factor
        if ctx.guard is not None and not bool(torch.isfinite(grad).all()):
            ctx.guard.overflowed()
            grad = torch.zeros_like(grad)
        return grad, None, None


def _register_shipped_configs() -> None:
    import open_clip

    known = set(open_clip.list_models())
    for path in CONFIG_DIR.glob("*.json"):
        if path.stem not in known:
            open_clip.add_model_config(path)


def parse_clip_spec(spec: str) -> tuple[str, str]:
    """``'ARCH:WEIGHTS'`` -> (arch, weights); a bare existing path -> ('', path)."""
    if ":" not in spec:
        if Path(spec).exists():
            return "", spec
        raise InputError(f"--clip '{spec}': expected ARCH:PRETRAINED (e.g. ViT-B-32:openai), "
                         "ARCH:/path/to/checkpoint, ARCH:random or auto")
    arch, weights = spec.split(":", 1)
    return arch, weights


@dataclass
class ClipModel:
    """A frozen CLIP model with the preprocessing it expects.

    Attributes
    ----------
    model : torch.nn.Module
        open_clip model, eval mode, no parameter gradients.
    tokenizer : callable
    name : str
        The resolved ``--clip`` spec.
    image_size : int
    mean, std : (3,) float32 tensors on the model's device
    precision : {'fp32', 'bf16', 'fp16'}
        Arithmetic of :meth:`encode_images` by default. ``model`` stays fp32 (text, exact
        scores); reduced precision runs a :func:`reduced_image_encoder` copy of its image tower.
    """

    model: torch.nn.Module
    tokenizer: object
    name: str
    image_size: int
    mean: torch.Tensor
    std: torch.Tensor
    precision: str = "fp32"
    _text_cache: dict = field(default_factory=dict)
    _fp16_scale: Fp16GradScale = field(default_factory=Fp16GradScale)
    _reduced: dict = field(default_factory=dict)  # precision -> reduced_image_encoder copy, made on first use

    @property
    def device(self) -> torch.device:
        return self.mean.device

    @torch.no_grad()
    def encode_text(self, text: str) -> torch.Tensor:
        """Unit text embedding (D,) float32, cached by text."""
        if text not in self._text_cache:
            tokens = self.tokenizer([text]).to(self.device)
            emb = self.model.encode_text(tokens).float()[0]
            self._text_cache[text] = emb / emb.norm()
        return self._text_cache[text]

    def encode_images(self, images: torch.Tensor, precision: str | None = None) -> torch.Tensor:
        """Unit image embeddings (B, D) float32 of normalised CLIP inputs (B, 3, S, S) float32; differentiable.

        ``precision`` overrides :attr:`precision` for this call ('fp32' for exact scores).
        """
        precision = precision or self.precision
        encode = self.model.encode_image if precision == "fp32" else self._reduced_encoder(precision)
        with self.autocast(precision):
            if precision == "fp16" and images.requires_grad and torch.is_grad_enabled():
                emb = self._fp16_scale.wrap(encode, images)
            else:
                emb = encode(images).float()
        return emb / emb.norm(dim=-1, keepdim=True)

    def _reduced_encoder(self, precision: str):
        if precision not in self._reduced:
            self._reduced[precision] = reduced_image_encoder(self.model.visual, AUTOCAST_DTYPES[precision],
                                                             self.device.type)
        visual = self._reduced[precision]

        def encode(images):
            out = visual(images)  # what model.encode_image does with its own tower
            if isinstance(out, dict):
                return out["pooled"]
            return out[0] if isinstance(out, (tuple, list)) else out

        return encode

    def autocast(self, precision: str | None = None):
        """Context in which the encoders compute in ``precision`` (default :attr:`precision`)."""
        dtype = AUTOCAST_DTYPES.get(precision or self.precision)
        if dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=dtype)


def load_clip(spec: str, device: str | torch.device = "cpu", precision: str = "fp32") -> ClipModel:
    """Load the CLIP model named by ``spec`` (see module docstring).

    ``precision`` ('auto', 'fp32', 'bf16', 'fp16') is resolved here (:func:`resolve_precision`),
    logged in one line, and kept in :attr:`ClipModel.precision`.
    """
    import open_clip

    device = torch.device(device)
    precision, why = resolve_precision(precision, device)
    spec = resolve_clip_spec(spec, device)
    _register_shipped_configs()
    arch, weights = parse_clip_spec(spec)
    if arch == "":
        raise InputError(f"--clip {weights}: name the architecture too, e.g. --clip ViT-B-32:{weights}")
    if arch not in open_clip.list_models():
        raise InputError(f"--clip '{spec}': unknown CLIP architecture '{arch}' "
                         f"(open_clip knows e.g. ViT-B-32, ViT-B-16, ViT-L-14, RN50)")
    if weights == "random":
        log.warning("*** CLIP '%s' has RANDOM weights: results mean nothing; use this for timing and tests only ***",
                    arch)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(0)  # the same random model in every process, so runs repeat
            model = open_clip.create_model(arch, pretrained=None)
    elif _looks_like_path(weights):
        model = _model_from_checkpoint(arch, Path(weights))
    else:
        model = _model_from_hub(arch, weights, spec)
    model = model.to(device).eval().requires_grad_(False)
    cfg = getattr(model.visual, "preprocess_cfg", {}) or {}
    size = model.visual.image_size
    size = size[0] if isinstance(size, (tuple, list)) else int(size)
    mean = torch.tensor(cfg.get("mean", OPENAI_MEAN), dtype=torch.float32, device=device)
    std = torch.tensor(cfg.get("std", OPENAI_STD), dtype=torch.float32, device=device)
    tokenizer = open_clip.get_tokenizer(arch)
    log.info("precision: CLIP image encoder in %s on %s (%s); text, view scores, field and optimiser in fp32",
             precision, device.type, why)
    return ClipModel(model, tokenizer, spec, size, mean, std, precision)


def _looks_like_path(weights: str) -> bool:
    return os.sep in weights or weights.startswith(".") or Path(weights).suffix in (
        ".pt", ".pth", ".bin", ".safetensors", ".ckpt")


def _model_from_hub(arch: str, tag: str, spec: str):
    import open_clip

    tags = open_clip.list_pretrained_tags_by_model(arch)
    if tag not in tags:
        raise InputError(f"--clip '{spec}': open_clip has no pretrained weights '{tag}' for {arch} "
                         f"(known: {', '.join(tags) or 'none'}; or pass ARCH:/path/to/checkpoint or ARCH:random)")
    if not _hub_cached(arch, tag) and not _hub_reachable():
        raise InputError(_unreachable_message(spec))
    try:
        return open_clip.create_model(arch, pretrained=tag)
    except (RuntimeError, FileNotFoundError, OSError) as exc:
        if "download" in str(exc).lower() or "connect" in str(exc).lower():
            raise InputError(_unreachable_message(spec)) from None
        raise


def _unreachable_message(spec: str) -> str:
    arch = spec.split(":", 1)[0]
    return (f"could not fetch CLIP weights '{spec}' (no route to the model hub and not in the local cache); "
            f"pass a local checkpoint with --clip {arch}:/path/to/weights.pt or set {CHECKPOINT_ENV}={arch}:/path")


def _hub_cached(arch: str, tag: str) -> bool:
    """Whether open_clip's download of (arch, tag) is already in the local cache."""
    import open_clip

    cfg = open_clip.pretrained.get_pretrained_cfg(arch, tag)
    repo = (cfg.get("hf_hub") or "").rstrip("/")
    if not repo:
        url = cfg.get("url", "")
        return bool(url) and (Path("~/.cache/clip").expanduser() / os.path.basename(url)).exists()
    try:
        from huggingface_hub import try_to_load_from_cache

        for name in ("open_clip_model.safetensors", "open_clip_pytorch_model.bin"):
            hit = try_to_load_from_cache(repo, name)
            if isinstance(hit, str):
                return True
    except ImportError:
        pass
    return False


def _hub_reachable(timeout: float = 5.0) -> bool:
    """A quick TCP check of the hub endpoint, so an offline run stops at once instead of retrying."""
    import socket
    from urllib.parse import urlparse

    if os.environ.get("HF_HUB_OFFLINE", "0") not in ("0", "", "false", "False"):
        return False
    try:
        from huggingface_hub import constants

        endpoint = urlparse(constants.ENDPOINT)
    except ImportError:
        return True
    host, port = endpoint.hostname, endpoint.port or (443 if endpoint.scheme == "https" else 80)
    try:
        socket.create_connection((host, port), timeout=timeout).close()
        return True
    except OSError:
        return False


def read_checkpoint(path: Path) -> dict:
    """A state dict from a checkpoint file, never unpickling arbitrary objects.

    ``.safetensors`` through safetensors; TorchScript archives (the original
    OpenAI files) through :mod:`hl.torchscript_weights`, which reads their
    tensors without running their code (``torch.jit.load`` would); anything
    else through ``torch.load(weights_only=True)``, which refuses pickled code.
    """
    from .mesh import check_input_file

    path = check_input_file(path, extensions=None, what="CLIP checkpoint")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        try:
            return load_file(str(path))
        except Exception as exc:
            raise InputError(f"{path}: not a readable safetensors checkpoint ({exc})") from None
    if _is_torchscript(path):
        from .torchscript_weights import read_torchscript_state_dict

        return read_torchscript_state_dict(path)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{path}: refused or unreadable CLIP checkpoint (only plain tensor state dicts "
                         f"are loaded, nothing is unpickled): {first}") from None
    if isinstance(data, dict) and isinstance(data.get("state_dict"), dict):
        data = data["state_dict"]
    if not isinstance(data, dict) or not all(isinstance(v, torch.Tensor) for v in data.values()):
        raise InputError(f"{path}: not a CLIP state dict (expected a mapping of names to tensors)")
    return {k.removeprefix("module."): v for k, v in data.items()}


def _is_torchscript(path: Path) -> bool:
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        return any("/code/" in name or name.startswith("code/") for name in archive.namelist())


def _is_openai_layout(state: dict) -> bool:
    return "input_resolution" in state or "context_length" in state


def _model_from_checkpoint(arch: str, path: Path):
    import open_clip

    state = read_checkpoint(path)
    openai = _is_openai_layout(state) or _is_torchscript(path)
    for key in ("input_resolution", "context_length", "vocab_size"):
        state.pop(key, None)
    model = open_clip.create_model(arch, pretrained=None, force_quick_gelu=openai)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise InputError(f"{path}: checkpoint does not match CLIP architecture {arch} "
                         f"({str(exc).splitlines()[0]})") from None
    return model

