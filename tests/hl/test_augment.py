"""The batched random perspective is torchvision's RandomPerspective, image by image, with the same draws."""

import pytest
import torch
from torchvision.transforms import InterpolationMode
from torchvision.transforms.functional import perspective

from hl.augment import augment_batch, perspective_grid, random_corners, random_perspective, warp
from hl.config import AugmentConfig


def corners_of(w, h):
    return [[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]]


def torchvision_random_perspective(images, config, generator, fill=1.0):
    """Reference: one torchvision ``perspective`` call per image, drawing as :func:`random_perspective` documents."""
    _, _, h, w = images.shape
    out = []
    for image in images:
        if torch.rand((), generator=generator).item() >= config.probability:
            out.append(image)
            continue
        end = random_corners(w, h, config.distortion, generator)
        out.append(perspective(image, corners_of(w, h), end, InterpolationMode.BILINEAR, fill=[fill] * image.shape[0]))
    return torch.stack(out)


@pytest.mark.parametrize("fill", [1.0, 0.25])
def test_batched_warp_equals_torchvision_perspective_including_fill(fill, device):
    torch.manual_seed(0)
    w, h = 48, 40  # not square: x and y scales must not be swapped
    images = torch.rand(4, 3, h, w).to(device)
    generator = torch.Generator().manual_seed(3)
    corners = [random_corners(w, h, 0.5, generator) for _ in range(len(images))]
    ours = warp(images, perspective_grid(corners, w, h, images.device), fill)
    assert ours.device == images.device
    theirs = torch.stack([perspective(im, corners_of(w, h), c, InterpolationMode.BILINEAR, fill=[fill] * 3)
                          for im, c in zip(images, corners)])
    assert torch.allclose(ours, theirs, atol=1e-5)
    # the corners do move: a sizeable share of each image is fill, and the warp is not the identity
    assert ((ours - fill).abs() < 1e-6).float().mean() > 0.05
    assert (ours - images).abs().mean() > 0.1


def test_batched_warp_gradient_equals_torchvision(device):
    torch.manual_seed(1)
    w = h = 32
    images = torch.rand(3, 3, h, w).to(device)
    weights = torch.randn(3, 3, h, w).to(device)
    corners = [random_corners(w, h, 0.5, torch.Generator().manual_seed(s)) for s in range(3)]
    x = images.clone().requires_grad_(True)
    (warp(x, perspective_grid(corners, w, h, x.device)) * weights).sum().backward()
    y = images.clone().requires_grad_(True)
    reference = torch.stack([perspective(im, corners_of(w, h), c, InterpolationMode.BILINEAR, fill=[1.0] * 3)
                             for im, c in zip(y, corners)])
    (reference * weights).sum().backward()
    assert torch.allclose(x.grad, y.grad, atol=1e-5)


def test_random_perspective_matches_per_image_torchvision_with_the_same_generator(device):
    torch.manual_seed(2)
    images = torch.rand(12, 3, 36, 36).to(device)  # the draws come from a CPU generator whatever the device
    config = AugmentConfig()
    ours = random_perspective(images, config, torch.Generator().manual_seed(7))
    theirs = torchvision_random_perspective(images, config, torch.Generator().manual_seed(7))
    assert torch.allclose(ours, theirs, atol=1e-5)
    # with p = 0.8 some images are kept exactly and the others are distorted
    kept = [bool(torch.equal(a, b)) for a, b in zip(ours, images)]
    assert 0 < sum(kept) < len(images)


def test_probability_zero_and_one():
    images = torch.rand(5, 3, 24, 24)
    generator = torch.Generator().manual_seed(0)
    assert torch.equal(random_perspective(images, AugmentConfig(probability=0.0), generator), images)
    warped = random_perspective(images, AugmentConfig(probability=1.0), generator)
    assert all(not torch.equal(a, b) for a, b in zip(warped, images))


def test_corner_jitter_covers_the_paper_range():
    generator = torch.Generator().manual_seed(0)
    w, h = 224, 224
    limit = int(0.5 * w / 2)  # distortion 0.5: up to a quarter of the side, inclusive
    moves = torch.tensor([random_corners(w, h, 0.5, generator) for _ in range(400)])  # (400, 4, 2)
    inward = torch.stack([moves[:, 0, 0], moves[:, 0, 1], w - 1 - moves[:, 1, 0], moves[:, 1, 1],
                          w - 1 - moves[:, 2, 0], h - 1 - moves[:, 2, 1], moves[:, 3, 0], h - 1 - moves[:, 3, 1]])
    assert inward.min() == 0 and inward.max() == limit


def test_augment_batch_is_copy_major_and_repeatable(device):
    images = torch.rand(2, 3, 20, 20).to(device)
    config = AugmentConfig(n_augments=3, probability=1.0)
    a = augment_batch(images, config, torch.Generator().manual_seed(5))
    b = augment_batch(images, config, torch.Generator().manual_seed(5))
    assert a.shape == (6, 3, 20, 20) and torch.equal(a, b)
    reference = torchvision_random_perspective(images.repeat(3, 1, 1, 1), config, torch.Generator().manual_seed(5))
    assert torch.allclose(a, reference, atol=1e-5)
    assert torch.equal(augment_batch(images, AugmentConfig(n_augments=0), torch.Generator()), images)


def test_random_resized_crop_is_torchvisions():
    """Same generator state -> torchvision's box; same box -> torchvision's pixels; gradients flow."""
    import torchvision.transforms as T
    import torchvision.transforms.functional as TF

    from hl.augment import random_resized_crop_box, random_resized_crops, resized_crop

    image = torch.rand(1, 3, 224, 224)
    for seed in range(20):
        for scale, ratio in (((0.1, 0.1), (3 / 4, 4 / 3)), ((0.05, 0.9), (0.5, 2.0)), ((1.0, 1.0), (3 / 4, 4 / 3))):
            torch.manual_seed(seed)
            expected = T.RandomResizedCrop.get_params(image, scale=scale, ratio=ratio)
            box = random_resized_crop_box(224, 224, scale, ratio, torch.Generator().manual_seed(seed))
            assert box == tuple(expected)
            assert torch.equal(resized_crop(image, box, 224), TF.resized_crop(image, *box, [224, 224], antialias=True))
    # all crops of a batch at once (one grid_sample): torchvision's values to float rounding, big crops too
    batch = torch.rand(6, 3, 224, 224)
    for scale in ((0.1, 0.1), (0.3, 1.0)):
        generator = torch.Generator().manual_seed(4)
        boxes = [random_resized_crop_box(224, 224, scale, (3 / 4, 4 / 3), generator) for _ in range(6)]
        got = random_resized_crops(batch, scale, (3 / 4, 4 / 3), torch.Generator().manual_seed(4))
        want = torch.cat([TF.resized_crop(batch[i:i + 1], *box, [224, 224], antialias=True)
                          for i, box in enumerate(boxes)])
        assert (got - want).abs().max() < 5e-5  # float32 rounding of the sampling positions
    x = torch.rand(3, 3, 64, 64, requires_grad=True)
    out = random_resized_crops(x, (0.1, 0.1), (3 / 4, 4 / 3), torch.Generator().manual_seed(0))
    assert out.shape == x.shape
    out.sum().backward()
    per_image = (x.grad != 0).flatten(1).float().mean(dim=1)
    assert ((per_image > 0.05) & (per_image < 0.3)).all()  # each image's gradient covers about its 10 % crop
