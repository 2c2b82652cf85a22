"""Differentiable image operations on the way into CLIP.

Random perspective (the paper's single augmentation: distortion 0.5,
probability 0.8, white fill), resizing to the CLIP input size and CLIP's
mean/std normalisation, all as torch ops so gradients reach the field.
Randomness comes from an explicit ``torch.Generator`` so runs are
reproducible and resumable.
"""

from __future__ import annotations

import torch
import torch.nn.functional as nnf
from torchvision.transforms import InterpolationMode
from torchvision.transforms.functional import perspective

from .config import AugmentConfig


def random_perspective(images: torch.Tensor, config: AugmentConfig, generator: torch.Generator,
                       fill: float = 1.0) -> torch.Tensor:
    """Distort each image (B, 3, H, W) with its own random perspective (with ``config.probability``).

    Corners move inwards by up to ``distortion * half size``, as in
    torchvision's RandomPerspective; the warp is torchvision's
    differentiable ``perspective`` (grid sampling).
    """
    out = []
    _, _, h, w = images.shape
    dx, dy = int(config.distortion * w / 2), int(config.distortion * h / 2)
    for image in images:
        if torch.rand((), generator=generator).item() >= config.probability:
            out.append(image)
            continue
        r = torch.randint(0, 10**9, (8,), generator=generator).tolist()
        jx = [v % (dx + 1) for v in r[:4]]
        jy = [v % (dy + 1) for v in r[4:]]
        start = [[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]]
        end = [[jx[0], jy[0]], [w - 1 - jx[1], jy[1]], [w - 1 - jx[2], h - 1 - jy[2]], [jx[3], h - 1 - jy[3]]]
        out.append(perspective(image, start, end, interpolation=InterpolationMode.BILINEAR, fill=[fill] * 3))
    return torch.stack(out)


def augment_batch(images: torch.Tensor, config: AugmentConfig, generator: torch.Generator) -> torch.Tensor:
    """The views CLIP sees: ``n_augments`` distorted copies of each view, or the views themselves."""
    if config.n_augments == 0:
        return images
    return torch.cat([random_perspective(images, config, generator) for _ in range(config.n_augments)])


def to_clip_input(images: torch.Tensor, size: int, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Resize (B, 3, H, W) in [0, 1] to ``size`` and normalise with CLIP's mean and std."""
    if images.shape[-1] != size or images.shape[-2] != size:
        images = nnf.interpolate(images, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    return (images - mean[None, :, None, None]) / std[None, :, None, None]
