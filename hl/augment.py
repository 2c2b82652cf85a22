"""Differentiable image operations on the way into CLIP.

Random perspective (the paper's single augmentation: torchvision's
``RandomPerspective`` with distortion 0.5, probability 0.8, white fill),
resizing to the CLIP input size and CLIP's mean/std normalisation, all as
torch ops so gradients reach the field. The warp is torchvision's
``perspective`` (same homography, sampling grid and fill blend) computed for
all distorted images of an iteration at once: one ``grid_sample`` instead of
one per image. Randomness comes from an explicit ``torch.Generator`` so runs
are reproducible and resumable.

Stylization's local crops are torchvision's ``RandomResizedCrop`` (same box
distribution, same draws from the same generator state, same antialiased
bilinear resize), as pure functions of the images and a generator.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as nnf

from .config import AugmentConfig


def random_perspective(images: torch.Tensor, config: AugmentConfig, generator: torch.Generator,
                       fill: float = 1.0) -> torch.Tensor:
    """Distort each image (B, C, H, W) with its own random perspective (with ``config.probability``).

    Corners move inwards by up to ``distortion * half size``, as in
    torchvision's RandomPerspective; the draws are made image by image, in
    order, from ``generator``.
    """
    b, _, h, w = images.shape
    picked, corners = [], []
    for i in range(b):
        if torch.rand((), generator=generator).item() < config.probability:
            picked.append(i)
            corners.append(random_corners(w, h, config.distortion, generator))
    if not picked:
        return images
    grid = perspective_grid(corners, w, h, images.device, images.dtype)
    if len(picked) == b:
        return warp(images, grid, fill)
    # warp the picked images only and put the batch back together in order: a stack forward, an unbind back
    # (index_select + index_copy made four full-batch passes, two each way)
    kept, chosen = images.unbind(0), set(picked)
    warped = iter(warp(torch.stack([kept[i] for i in picked]), grid, fill).unbind(0))
    return torch.stack([next(warped) if i in chosen else kept[i] for i in range(b)])


def random_corners(w: int, h: int, distortion: float, generator: torch.Generator) -> list[list[int]]:
    """Where the corners go: [top-left, top-right, bottom-right, bottom-left] as [x, y] pixels.

    Each corner moves inwards by a uniform integer in [0, distortion * half size] along x and y.
    """
    dx, dy = int(distortion * w / 2), int(distortion * h / 2)
    r = torch.randint(0, 10**9, (8,), generator=generator).tolist()
    jx = [v % (dx + 1) for v in r[:4]]
    jy = [v % (dy + 1) for v in r[4:]]
    return [[jx[0], jy[0]], [w - 1 - jx[1], jy[1]], [w - 1 - jx[2], h - 1 - jy[2]], [jx[3], h - 1 - jy[3]]]


def perspective_grid(corners: list[list[list[int]]], w: int, h: int, device: torch.device,
                     dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Sampling grids (N, H, W, 2) of ``dtype`` for ``grid_sample`` that move the image corners to ``corners``.

    As torchvision's ``perspective(img, startpoints=image corners,
    endpoints=corners[n])``: the homography from output to input pixels is
    solved by least squares in float64, rounded to float32, then applied
    in ``dtype`` at the output pixel centres.
    """
    start = torch.tensor([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=torch.float64)
    end = torch.tensor(corners, dtype=torch.float64)  # (N, 4, 2)
    x, y = end[..., 0], end[..., 1]
    u, v = start[:, 0], start[:, 1]
    one, zero = torch.ones_like(x), torch.zeros_like(x)
    rows_u = torch.stack([x, y, one, zero, zero, zero, -u * x, -u * y], dim=-1)
    rows_v = torch.stack([zero, zero, zero, x, y, one, -v * x, -v * y], dim=-1)
    system = torch.stack([rows_u, rows_v], dim=2).reshape(-1, 8, 8)  # rows 2i, 2i+1: corner i's u and v
    target = start.reshape(1, 8, 1).expand(len(end), 8, 1)
    coeffs = torch.linalg.lstsq(system, target, driver="gels").solution[..., 0].to(torch.float32).to(device, dtype)

    # output pixel centres (px, py) against per-image coefficients (N, 1, 1), elementwise: torchvision's
    # (H W, 3) x (3, 2) matmul does the same sums but is slow for an inner size of 3
    px = torch.linspace(0.5, w - 0.5, steps=w, device=device, dtype=dtype)[None, None, :]
    py = torch.linspace(0.5, h - 0.5, steps=h, device=device, dtype=dtype)[None, :, None]
    theta = coeffs[:, :6] / torch.tensor([0.5 * w] * 3 + [0.5 * h] * 3, device=device, dtype=dtype)  # to [0, 2]
    a, b, c, d, e, f = (theta[:, i, None, None] for i in range(6))
    g, k = coeffs[:, 6, None, None], coeffs[:, 7, None, None]
    denominator = g * px + k * py + 1
    grid_x = (a * px + b * py + c) / denominator - 1.0
    grid_y = (d * px + e * py + f) / denominator - 1.0
    return torch.stack([grid_x, grid_y], dim=-1)


def warp(images: torch.Tensor, grid: torch.Tensor, fill: float = 1.0) -> torch.Tensor:
    """Bilinear sampling of images (N, C, H, W) at ``grid`` (N, H, W, 2), ``fill`` where it leaves the image.

    The blend is torchvision's: ``sampled * inside + (1 - inside) * fill``, with
    ``inside`` the share of each output pixel's bilinear weight that falls
    inside the image (computed without gradient, it does not depend on the image).
    """
    def sample(x):
        return nnf.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)

    with torch.no_grad():
        inside = sample(images.new_ones(1, 1, *images.shape[2:]).expand(len(images), 1, -1, -1))
    return sample(images) * inside + (1.0 - inside) * fill


def augment_batch(images: torch.Tensor, config: AugmentConfig, generator: torch.Generator) -> torch.Tensor:
    """The views CLIP sees: ``n_augments`` distorted copies of each view (copy-major), or the views themselves."""
    if config.n_augments == 0:
        return images
    copies = images.repeat(config.n_augments, 1, 1, 1) if config.n_augments > 1 else images
    return random_perspective(copies, config, generator)


def to_clip_input(images: torch.Tensor, size: int, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Resize (B, 3, H, W) in [0, 1] to ``size`` and normalise with CLIP's mean and std."""
    if images.shape[-1] != size or images.shape[-2] != size:
        images = nnf.interpolate(images, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    return (images - mean[None, :, None, None]) / std[None, :, None, None]


def random_resized_crop_box(height: int, width: int, scale: tuple[float, float], ratio: tuple[float, float],
                            generator: torch.Generator) -> tuple[int, int, int, int]:
    """A crop box ``(top, left, h, w)`` drawn as torchvision's ``RandomResizedCrop.get_params`` draws it.

    Up to 10 tries of an area share in ``scale`` and a log-uniform aspect
    ratio in ``ratio``; the first box that fits is placed uniformly; if none
    fits, the largest centred box within the ratio range. Drawn from
    ``generator`` in torchvision's order, so the same generator state gives
    torchvision's box.
    """
    area = height * width
    log_ratio = torch.log(torch.tensor(ratio, dtype=torch.float32))
    for _ in range(10):
        target_area = area * torch.empty(1).uniform_(scale[0], scale[1], generator=generator).item()
        aspect = math.exp(torch.empty(1).uniform_(float(log_ratio[0]), float(log_ratio[1]),
                                                  generator=generator).item())
        w = int(round(math.sqrt(target_area * aspect)))
        h = int(round(math.sqrt(target_area / aspect)))
        if 0 < w <= width and 0 < h <= height:
            top = int(torch.randint(0, height - h + 1, size=(1,), generator=generator).item())
            left = int(torch.randint(0, width - w + 1, size=(1,), generator=generator).item())
            return top, left, h, w
    in_ratio = width / height
    if in_ratio < min(ratio):
        w, h = width, int(round(width / min(ratio)))
    elif in_ratio > max(ratio):
        h, w = height, int(round(height * max(ratio)))
    else:
        w, h = width, height
    return (height - h) // 2, (width - w) // 2, h, w


def resized_crop(images: torch.Tensor, box: tuple[int, int, int, int], size) -> torch.Tensor:
    """Crop ``box`` = (top, left, h, w) out of images (B, C, H, W) and resize it to ``size`` (int or (h, w)).

    As torchvision's ``resized_crop`` on tensors: bilinear, ``align_corners=False``, antialiased; differentiable.
    """
    top, left, h, w = box
    size = (size, size) if isinstance(size, int) else tuple(size)
    crop = images[..., top:top + h, left:left + w]
    return nnf.interpolate(crop, size=size, mode="bilinear", align_corners=False, antialias=True)


def random_resized_crops(images: torch.Tensor, scale: tuple[float, float], ratio: tuple[float, float],
                         generator: torch.Generator) -> torch.Tensor:
    """Each image (B, C, H, W) cropped at its own random box (:func:`random_resized_crop_box`) and resized
    back to (H, W): torchvision's ``RandomResizedCrop((H, W), scale, ratio)``, one draw per image, in order."""
    _, _, h, w = images.shape
    boxes = [random_resized_crop_box(h, w, scale, ratio, generator) for _ in range(len(images))]
    return resized_crops(images, boxes, (h, w))


def resized_crops(images: torch.Tensor, boxes: list, size: tuple[int, int]) -> torch.Tensor:
    """:func:`resized_crop` of each image (B, C, H, W) at its own box, as one ``grid_sample`` where it can.

    A crop no larger than ``size`` is upsampled, where the antialiased and the
    plain bilinear resize agree; its sampling grid is exactly the resize's
    (source ``(j + 0.5) * w / W - 0.5`` inside the crop, clamped to its edge
    pixels), so all such crops of an iteration go through one batched
    ``grid_sample`` (same values as torchvision's to float rounding). Larger
    crops take :func:`resized_crop` one by one.
    """
    b, _, in_h, in_w = images.shape
    out_h, out_w = size
    up = [i for i, (_, _, h, w) in enumerate(boxes) if h <= out_h and w <= out_w]
    out = [None] * b
    for i in set(range(b)) - set(up):
        out[i] = resized_crop(images[i:i + 1], boxes[i], size)
    if up:
        dev, dtype = images.device, images.dtype
        t = torch.tensor([boxes[i] for i in up], dtype=torch.float64)  # (U, 4): top, left, h, w
        j = torch.arange(out_w, dtype=torch.float64)
        k = torch.arange(out_h, dtype=torch.float64)
        x = t[:, 1:2] + torch.minimum(torch.clamp((j[None] + 0.5) * t[:, 3:4] / out_w - 0.5, min=0), t[:, 3:4] - 1)
        y = t[:, 0:1] + torch.minimum(torch.clamp((k[None] + 0.5) * t[:, 2:3] / out_h - 0.5, min=0), t[:, 2:3] - 1)
        gx = ((x + 0.5) / in_w * 2 - 1)[:, None, :].expand(-1, out_h, -1)
        gy = ((y + 0.5) / in_h * 2 - 1)[:, :, None].expand(-1, -1, out_w)
        grid = torch.stack([gx, gy], dim=-1).to(dev, dtype)
        index = torch.tensor(up, device=dev)
        sampled = nnf.grid_sample(images.index_select(0, index), grid, mode="bilinear", padding_mode="border",
                                  align_corners=False)
        if len(up) == b:
            return sampled
        for n, i in enumerate(up):
            out[i] = sampled[n:n + 1]
    return torch.cat(out)
