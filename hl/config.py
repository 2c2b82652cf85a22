"""Configuration as data: one documented dataclass per stage, presets by name.

The resolved :class:`HighlightConfig` is written into every run directory as
``config.json`` and can be read back with :func:`config_from_dict`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field as _field
from typing import Any

from .errors import InputError

#: Accepted values of ``HighlightConfig.precision``.
PRECISIONS = ("auto", "fp32", "bf16", "fp16")


@dataclass
class FieldConfig:
    """The neural field (paper: 3 -> 256, 4 hidden blocks, 2-way softmax)."""

    width: int = 256
    """Hidden width of the MLP."""
    depth: int = 4
    """Number of hidden width->width blocks (Linear, ReLU, LayerNorm)."""


@dataclass
class RenderConfig:
    """How the mesh is drawn for CLIP."""

    resolution: int = 224
    """Render size in pixels (square); resized to the CLIP input size if different."""
    fov: float = math.pi / 3
    """Vertical field of view of the perspective camera, radians."""
    radius: float = 2.0
    """Camera distance from the origin (the mesh fills the unit sphere)."""
    highlight_color: tuple[float, float, float] = (204 / 255, 1.0, 0.0)
    """Colour of p = 1 (RGB in [0, 1])."""
    base_color: tuple[float, float, float] = (180 / 255, 180 / 255, 180 / 255)
    """Colour of p = 0."""
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Colour off the mesh."""
    ambient: float = 0.4
    """Shading = ambient + diffuse * |cos(normal, view)| (a head light)."""
    diffuse: float = 0.6
    supersample: int = 1
    """Rasterise at this factor and average-pool down (anti-aliasing)."""
    backend: str = "auto"
    """Rasteriser: 'embree' (embreex ray casting), 'torch' (z-buffer reference), or 'auto'."""


@dataclass
class ViewSampling:
    """Which views are rendered each iteration: the primary view and the spread around it.

    Shared by a highlight (:class:`ViewConfig`) and a stylization (``hl.stylize``'s ``StyleConfig.views``).
    """

    n_views: int = 5
    """Views per iteration (their CLIP embeddings are averaged)."""
    elev_std: float = math.pi / 4
    """Std of elevation around the primary view, radians."""
    azim_std: float = 2 * math.pi / 4
    """Std of azimuth around the primary view, radians."""
    primary_view: tuple[float, float] | None = None
    """(azimuth, elevation) in radians; None = pick automatically from a ring."""
    ring_views: int = 12
    """Views on the 360-degree ring scored by CLIP to pick the primary view."""
    ring_elevation: float = 0.0
    """Elevation of that ring, radians."""


@dataclass
class ViewConfig(ViewSampling):
    """Which views are rendered each iteration, drawn from a bank rasterised once."""

    bank_size: int = 256
    """Views rasterised once and drawn from each iteration (0 = rasterise fresh views every iteration)."""


@dataclass
class AugmentConfig:
    """Random perspective augmentation of each render (paper: 1 augmentation)."""

    n_augments: int = 1
    """Augmented copies per view (0 = none)."""
    distortion: float = 0.5
    """RandomPerspective distortion scale."""
    probability: float = 0.8
    """Chance that a copy is distorted."""


@dataclass
class OptimConfig:
    """The optimisation."""

    iterations: int = 2500
    lr: float = 1e-4
    """Adam learning rate."""
    seed: int = 0
    field_budget: int | None = 2048
    """Evaluate the field each iteration on at most this many surface anchors
    that the sampled views see, and interpolate to pixels; None = exact mode
    (every vertex every iteration, as the official code). Meshes with fewer
    vertices than the budget are always exact."""
    checkpoint_every: int = 100
    """Write a resumable checkpoint every this many iterations (0 = only on interrupt)."""
    snapshot_every: int = 0
    """Iterations between progress snapshots (0 = about 6 over the run)."""


@dataclass
class HighlightConfig:
    """Everything that decides a highlight run."""

    object: str = ""
    """Object noun in the prompt, e.g. 'dog'."""
    region: str = ""
    """Region noun, e.g. 'hat'."""
    prompt_template: str = "A 3D render of a gray {object} with highlighted {region}"
    clip: str = "auto"
    """'ARCH:PRETRAINED' (open_clip names), 'ARCH:/path/to/checkpoint', a checkpoint path,
    'ARCH:random', or 'auto' (ViT-L-14:openai on CUDA, ViT-B-32:openai on CPU)."""
    device: str = "auto"
    """'auto', 'cpu', 'cuda' or 'cuda:N'."""
    precision: str = "auto"
    """Arithmetic of the CLIP encoders: 'fp32', 'bf16', 'fp16', or 'auto' (resolved when the run
    starts and recorded here). The field, shading, loss and optimiser are always fp32."""
    threads: int = 0
    """Torch CPU threads for the run (0 = torch's default). The number actually used is recorded
    here, because results on CPU are bit-identical only at the same thread count."""
    up: str = "y"
    """Which axis of the input mesh points up: x, y, z, -x, -y, -z."""
    threshold: float = 0.5
    """Final mask: p >= threshold."""
    field: FieldConfig = _field(default_factory=FieldConfig)
    render: RenderConfig = _field(default_factory=RenderConfig)
    views: ViewConfig = _field(default_factory=ViewConfig)
    augment: AugmentConfig = _field(default_factory=AugmentConfig)
    optim: OptimConfig = _field(default_factory=OptimConfig)

    @property
    def prompt(self) -> str:
        return self.prompt_template.format(object=self.object, region=self.region)

    def validate(self) -> "HighlightConfig":
        """Raise :class:`InputError` for out-of-range settings; return self."""
        checks = [
            (self.optim.iterations >= 0, "iterations must be >= 0"),
            (self.optim.lr > 0, "learning rate must be > 0"),
            (self.views.n_views >= 1, "views must be >= 1"),
            (self.views.bank_size >= 0, "bank size must be >= 0"),
            (self.views.ring_views >= 1, "ring views must be >= 1"),
            (self.augment.n_augments >= 0, "augments must be >= 0"),
            (0 <= self.augment.distortion <= 1, "distortion must lie in [0, 1]"),
            (0 <= self.augment.probability <= 1, "augment probability must lie in [0, 1]"),
            (16 <= self.render.resolution <= 2048, "resolution must lie in [16, 2048]"),
            (1 <= self.render.supersample <= 4, "supersample must lie in [1, 4]"),
            (0 < self.render.fov < math.pi, "fov must lie in (0, pi)"),
            (self.render.radius > 1, "camera radius must be > 1 (the mesh fills the unit sphere)"),
            (self.render.backend in ("auto", "embree", "torch"), "render backend must be auto, embree or torch"),
            (1 <= self.field.width <= 8192 and 0 <= self.field.depth <= 64, "field width/depth out of range"),
            (all(_is_rgb(c) for c in (self.render.highlight_color, self.render.base_color, self.render.background)),
             "colours must be three numbers in [0, 1]"),
            (self.render.ambient >= 0 and self.render.diffuse >= 0, "ambient and diffuse must be >= 0"),
            (self.views.elev_std >= 0 and self.views.azim_std >= 0, "view spreads must be >= 0"),
            (self.views.primary_view is None or (len(self.views.primary_view) == 2
                                                 and abs(self.views.primary_view[1]) <= math.pi / 2),
             "primary view must be (azimuth, elevation) with |elevation| <= pi/2"),
            (self.optim.snapshot_every >= 0, "snapshot interval must be >= 0"),
            (self.optim.field_budget is None or self.optim.field_budget >= 16, "field budget must be >= 16"),
            (self.optim.checkpoint_every >= 0, "checkpoint interval must be >= 0"),
            (0 < self.threshold < 1, "threshold must lie in (0, 1)"),
            (self.precision in PRECISIONS, f"precision must be one of {', '.join(PRECISIONS)}"),
            (0 <= self.threads <= 1024, "threads must lie in [0, 1024] (0 = torch's default)"),
            (bool(self.object.strip()) and bool(self.region.strip()), "both an object and a region are needed"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)
        try:
            self.prompt
        except (KeyError, IndexError, ValueError):
            raise InputError(f"prompt template '{self.prompt_template}' may only use {{object}} and {{region}}") from None
        return self


def _is_rgb(color) -> bool:
    return len(color) == 3 and all(0 <= c <= 1 for c in color)


def preset(name: str = "paper", **overrides) -> HighlightConfig:
    """A named configuration.

    ``paper`` is the paper's / official code's setup: 2500 iterations of
    Adam(1e-4), 5 views around the primary view, 1 augmentation, 224 px.
    ``fast`` is a quick look on a CPU (500 iterations, lr 3e-4).
    """
    if name not in PRESETS:
        raise InputError(f"unknown preset '{name}' (choose from {', '.join(PRESETS)})")
    config = PRESETS[name]()
    for key, value in overrides.items():
        setattr(config, key, value)
    return config


def _fast() -> HighlightConfig:
    config = HighlightConfig()
    config.optim.iterations = 500
    config.optim.lr = 3e-4
    return config


PRESETS = {"paper": HighlightConfig, "fast": _fast}


def config_to_dict(config: HighlightConfig) -> dict[str, Any]:
    """JSON-ready dict of the whole config."""
    return dataclasses.asdict(config)


def config_from_dict(data: dict[str, Any]) -> HighlightConfig:
    """Rebuild a config from :func:`config_to_dict` output, checking field names and types."""
    if not isinstance(data, dict):
        raise InputError("config must be a JSON object")
    if "precision" not in data:  # written before the setting existed: those runs computed in fp32
        data = {**data, "precision": "fp32"}
    return _build(HighlightConfig, data, "config")


def _build(cls, data: dict, where: str):
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(names)
    if unknown:
        raise InputError(f"{where}: unknown setting(s) {', '.join(sorted(unknown))}")
    default = cls()
    kwargs = {}
    for name, value in data.items():
        current = getattr(default, name)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise InputError(f"{where}.{name}: expected an object")
            kwargs[name] = _build(type(current), value, f"{where}.{name}")
        else:
            kwargs[name] = _coerce(value, current, f"{where}.{name}", names[name])
    return cls(**kwargs)


def _coerce(value, default, where: str, f: dataclasses.Field):
    optional = "None" in str(f.type)
    if value is None:
        if optional:
            return None
        raise InputError(f"{where}: must not be null")
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{where}: expected true/false")
        return value
    if isinstance(default, int) or (default is None and "int" in str(f.type)):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{where}: expected an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"{where}: expected a finite number")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise InputError(f"{where}: expected a string")
        return value
    if isinstance(default, tuple) or (default is None and "tuple" in str(f.type)):
        if not isinstance(value, (list, tuple)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value):
            raise InputError(f"{where}: expected a list of numbers")
        return tuple(float(v) for v in value)
    return value
