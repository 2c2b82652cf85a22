"""Configuration of a stylization: documented dataclasses, presets ``paper`` and ``fast``.

The resolved :class:`StyleConfig` is written into every stylize run
directory as ``config.json`` and read back by :func:`style_config_from_dict`
with the same strict checking as a highlight's (:func:`hl.config.config_from_dict`):
unknown names, wrong types and nulls where none is allowed are refused.

The ``paper`` preset is Text2Mesh's published setup (Michel et al., CVPR
2022): 1500 iterations of Adam at 5e-4, decayed by 0.9 every 100
iterations; 5 views around the primary view; per iteration one full-image
augmentation and 4 local crops (10 % of the area) of the coloured renders
and 4 of the gray renders of the displaced geometry; Fourier features with
sigma 5 and 256 frequencies; displacement at most 0.1 of the radius.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field as _field
from typing import Any

from ..config import PRECISIONS, ViewSampling, _build, _is_rgb
from ..errors import InputError


@dataclass
class StyleFieldConfig:
    """The neural style field (Text2Mesh's network)."""

    width: int = 256
    """Width of every hidden layer."""
    depth: int = 4
    """Linear(width, width) + ReLU layers of the shared trunk after its first layer."""
    branch_depth: int = 2
    """Linear + ReLU layers of the colour and of the displacement branch before their output layers."""
    n_frequencies: int = 256
    """Random Fourier frequencies of the position encoding (the input is kept beside them)."""
    sigma: float = 5.0
    """Standard deviation of those frequencies, in cycles per unit of the normalised frame."""
    max_displacement: float = 0.1
    """Largest displacement along the normal, as a share of the radius (0.1 * tanh)."""


@dataclass
class StyleRenderConfig:
    """How the displaced, coloured mesh is drawn for CLIP."""

    resolution: int = 224
    """Render size in pixels (square); resized to the CLIP input size if different."""
    fov: float = math.pi / 3
    """Vertical field of view of the perspective camera, radians."""
    radius: float = 2.0
    """Camera distance from the origin (the mesh fills the unit sphere)."""
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Colour off the mesh."""
    gray: float = 0.5
    """Colour of the geometry-only renders (Text2Mesh's 0.5), and of the field before it learns."""
    ambient: float = 0.4
    """Shading = ambient + diffuse * |cos(face normal of the displaced surface, light)|."""
    diffuse: float = 0.6
    light: tuple[float, float] = (math.pi / 4, math.pi / 6)
    """Direction of the light, fixed to the camera: angles (to the right, up) in radians away from the
    view direction. Off the view axis, as Text2Mesh's camera-fixed light (45 degrees to the right):
    under a head light, (0, 0), a bump and a dent look the same and a face seen head-on shades the
    same whatever its small tilt, so relief gets no signal."""
    backend: str = "auto"
    """Ray caster: 'embree' (embreex), 'torch' (the z-buffer reference), or 'auto'."""
    raster_every: int = 0
    """Rebuild the ray-casting scene of the displaced mesh every this many iterations (1 = every
    iteration; 0 = automatic, :func:`auto_raster_every`: 1 below ``AUTO_RASTER_FACES`` faces, else 4;
    a run records the number it used). Shading always uses the current displacement; only which face
    a pixel sees can lag."""


#: From this many faces on, the automatic ``raster_every`` rebuilds the scene every 4 iterations: embreex
#: has no refit, so a rebuild is a new scene (about 2 s at 1M faces on a 2-core CPU, 1.2x the bare CLIP
#: step with it every iteration, 1.09x every 4), and a recovery through the renderer did as well with a
#: scene 4 iterations old (docs/stylize.md).
AUTO_RASTER_FACES = 250_000


def auto_raster_every(n_faces: int) -> int:
    """The automatic scene-rebuild interval for a mesh of ``n_faces`` faces: 1 below AUTO_RASTER_FACES, else 4."""
    return 1 if n_faces < AUTO_RASTER_FACES else 4


#: Views as for a highlight, without a bank: the geometry moves, so every iteration renders afresh.
StyleViewConfig = ViewSampling


@dataclass
class StyleAugmentConfig:
    """The images CLIP sees per iteration: each term is one augmentation of all views."""

    n_full: int = 1
    """Full-image augmentations of the coloured renders (random perspective)."""
    n_local: int = 4
    """Local-crop augmentations of the coloured renders (random resized crop, then perspective)."""
    n_geometry: int = 4
    """Local-crop augmentations of the gray renders of the displaced geometry (Text2Mesh's geoloss)."""
    crop_scale: float = 0.1
    """Area share of a local crop (torchvision's RandomResizedCrop with scale (s, s))."""
    crop_ratio: tuple[float, float] = (3 / 4, 4 / 3)
    """Aspect-ratio range of a local crop."""
    distortion: float = 0.5
    """RandomPerspective distortion scale."""
    probability: float = 0.8
    """Chance that an image is distorted."""


@dataclass
class StyleOptimConfig:
    """The optimisation."""

    iterations: int = 1500
    lr: float = 5e-4
    """Adam learning rate at the start."""
    lr_decay: float = 0.9
    """Multiply the learning rate by this every ``decay_every`` iterations (set from the iteration
    count at every step, so a resumed run continues on the same schedule)."""
    decay_every: int = 100
    seed: int = 0
    field_budget: int | None = 4096
    """Evaluate the field each iteration at this many surface anchors and interpolate to the
    vertices; None = at every vertex (exact). Meshes with fewer vertices are always exact."""
    checkpoint_every: int = 100
    """Write a resumable checkpoint every this many iterations (0 = only at the end or on interrupt)."""
    snapshot_every: int = 0
    """Iterations between progress snapshots (0 = about 6 over the run)."""


@dataclass
class WithinConfig:
    """Localised stylization: where the style may go (set by ``--within`` & co.)."""

    mode: str = "whole"
    """'whole' (the entire mesh), 'soft' (colour and displacement blended by p) or 'mask'
    (by p >= threshold)."""
    threshold: float = 0.5
    """Mask mode: the region is p >= this."""
    source: str = ""
    """Where p came from (a run directory, a probabilities file, or 'OBJECT/REGION'), for the record."""


MODES = ("whole", "soft", "mask")


@dataclass
class StyleConfig:
    """Everything that decides a stylize run."""

    prompt: str = ""
    """The text, e.g. 'a shoe made of cactus' (used as CLIP's text as it is)."""
    clip: str = "auto"
    """'ARCH:PRETRAINED', 'ARCH:/path/to/checkpoint', 'ARCH:random' or 'auto' (as for a highlight)."""
    device: str = "auto"
    """'auto', 'cpu', 'cuda' or 'cuda:N'."""
    precision: str = "auto"
    """Arithmetic of CLIP's image encoder: 'fp32', 'bf16', 'fp16' or 'auto' (resolved when the run
    starts and recorded here). The field, rendering, loss and optimiser are always fp32."""
    threads: int = 0
    """Torch CPU threads (0 = torch's default); the number used is recorded."""
    up: str = "y"
    """Which axis of the input mesh points up: x, y, z, -x, -y, -z."""
    field: StyleFieldConfig = _field(default_factory=StyleFieldConfig)
    render: StyleRenderConfig = _field(default_factory=StyleRenderConfig)
    views: StyleViewConfig = _field(default_factory=StyleViewConfig)
    augment: StyleAugmentConfig = _field(default_factory=StyleAugmentConfig)
    optim: StyleOptimConfig = _field(default_factory=StyleOptimConfig)
    within: WithinConfig = _field(default_factory=WithinConfig)

    def validate(self) -> "StyleConfig":
        """Raise :class:`InputError` for out-of-range settings; return self."""
        f, r, v, a, o, w = self.field, self.render, self.views, self.augment, self.optim, self.within
        checks = [
            (bool(self.prompt.strip()), "the prompt is empty (say what the style is, e.g. --prompt "
                                        "'a shoe made of cactus')"),
            (o.iterations >= 0, "iterations must be >= 0"),
            (o.lr > 0, "learning rate must be > 0"),
            (0 < o.lr_decay <= 1, "learning-rate decay must lie in (0, 1]"),
            (o.decay_every >= 1, "decay interval must be >= 1"),
            (o.field_budget is None or o.field_budget >= 16, "field budget must be >= 16"),
            (o.checkpoint_every >= 0, "checkpoint interval must be >= 0"),
            (o.snapshot_every >= 0, "snapshot interval must be >= 0"),
            (v.n_views >= 1, "views must be >= 1"),
            (v.ring_views >= 1, "ring views must be >= 1"),
            (v.elev_std >= 0 and v.azim_std >= 0, "view spreads must be >= 0"),
            (v.primary_view is None or (len(v.primary_view) == 2 and abs(v.primary_view[1]) <= math.pi / 2),
             "primary view must be (azimuth, elevation) with |elevation| <= pi/2"),
            (min(a.n_full, a.n_local, a.n_geometry) >= 0 and a.n_full + a.n_local + a.n_geometry >= 1,
             "augmentation counts must be >= 0 and at least one term is needed"),
            (0 < a.crop_scale <= 1, "crop scale must lie in (0, 1]"),
            (len(a.crop_ratio) == 2 and 0 < a.crop_ratio[0] <= a.crop_ratio[1], "crop ratio must be (lo, hi), "
                                                                              "0 < lo <= hi"),
            (0 <= a.distortion <= 1, "distortion must lie in [0, 1]"),
            (0 <= a.probability <= 1, "augment probability must lie in [0, 1]"),
            (16 <= r.resolution <= 2048, "resolution must lie in [16, 2048]"),
            (0 < r.fov < math.pi, "fov must lie in (0, pi)"),
            (r.radius > 1, "camera radius must be > 1 (the mesh fills the unit sphere)"),
            (r.backend in ("auto", "embree", "torch"), "render backend must be auto, embree or torch"),
            (_is_rgb(r.background) and 0 <= r.gray <= 1, "colours must lie in [0, 1]"),
            (r.ambient >= 0 and r.diffuse >= 0, "ambient and diffuse must be >= 0"),
            (len(r.light) == 2 and all(abs(a) < math.pi / 2 for a in r.light),
             "light angles must lie in (-pi/2, pi/2)"),
            (r.raster_every >= 0, "raster interval must be >= 1 (or 0: automatic)"),
            (1 <= f.width <= 8192 and 0 <= f.depth <= 64 and 0 <= f.branch_depth <= 64,
             "field width/depth out of range"),
            (1 <= f.n_frequencies <= 65536 and f.sigma > 0, "Fourier features: frequencies >= 1, sigma > 0"),
            (0 <= f.max_displacement <= 1, "max displacement must lie in [0, 1] (share of the radius)"),
            (w.mode in MODES, f"within mode must be one of {', '.join(MODES)}"),
            (0 < w.threshold < 1, "threshold must lie in (0, 1)"),
            (self.precision in PRECISIONS, f"precision must be one of {', '.join(PRECISIONS)}"),
            (0 <= self.threads <= 1024, "threads must lie in [0, 1024] (0 = torch's default)"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)
        return self

    @property
    def images_per_iteration(self) -> int:
        """How many images CLIP encodes per iteration (45 with the paper preset)."""
        a = self.augment
        return (a.n_full + a.n_local + a.n_geometry) * self.views.n_views


def style_preset(name: str = "paper", **overrides) -> StyleConfig:
    """A named stylize configuration.

    ``paper``: Text2Mesh's setup (module docstring), 45 CLIP images per iteration.
    ``fast``: a quicker look: 500 iterations at lr 1e-3 (decay every 50), 1 full-image and
    2 + 2 local crops (25 CLIP images per iteration, 0.56 of the paper's CLIP work).
    """
    if name not in STYLE_PRESETS:
        raise InputError(f"unknown preset '{name}' (choose from {', '.join(STYLE_PRESETS)})")
    config = STYLE_PRESETS[name]()
    for key, value in overrides.items():
        setattr(config, key, value)
    return config


def _fast() -> StyleConfig:
    config = StyleConfig()
    config.optim.iterations = 500
    config.optim.lr = 1e-3
    config.optim.decay_every = 50
    config.augment.n_local = 2
    config.augment.n_geometry = 2
    return config


STYLE_PRESETS = {"paper": StyleConfig, "fast": _fast}


def style_config_to_dict(config: StyleConfig) -> dict[str, Any]:
    """JSON-ready dict of the whole config."""
    return dataclasses.asdict(config)


def style_config_from_dict(data: dict[str, Any]) -> StyleConfig:
    """Rebuild a config from :func:`style_config_to_dict` output, checking names and types."""
    if not isinstance(data, dict):
        raise InputError("config must be a JSON object")
    return _build(StyleConfig, data, "config")
