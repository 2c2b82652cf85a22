"""Segmentation scores: Rand index, per-class IoU, Hungarian mIoU."""

import itertools

import numpy as np
import pytest

from segmentation.metrics import hungarian_miou, mean_iou, per_class_iou, rand_index


def brute_rand(a, b, w):
    agree = total = 0.0
    for i, j in itertools.combinations(range(len(a)), 2):
        total += w[i] * w[j]
        agree += w[i] * w[j] * ((a[i] == a[j]) == (b[i] == b[j]))
    return agree / total


@pytest.mark.parametrize("seed", range(3))
def test_rand_index_matches_pair_counting(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.integers(0, 3, 25), rng.integers(0, 4, 25)
    assert rand_index(a, b) == pytest.approx(brute_rand(a, b, np.ones(25)))
    w = rng.random(25)
    assert rand_index(a, b, w) == pytest.approx(brute_rand(a, b, w))


def test_label_agnostic_scores_ignore_ids():
    rng = np.random.default_rng(0)
    gt = rng.integers(0, 5, 200)
    renamed = np.array([3, 0, 4, 1, 2])[gt] + 10
    assert rand_index(renamed, gt) == 1.0
    assert hungarian_miou(renamed, gt) == pytest.approx(1.0)
    merged = np.where(gt == 4, 0, gt)  # two segments predicted as one: one is unmatched
    assert hungarian_miou(merged, gt) < 0.85


def test_per_class_iou_area_weighted():
    pred = np.array([0, 0, 1, 1])
    gt = np.array([0, 1, 1, 1])
    assert per_class_iou(pred, gt, 3) == pytest.approx([0.5, 2 / 3, np.nan], nan_ok=True)
    area = np.array([1.0, 3.0, 1.0, 1.0])
    assert per_class_iou(pred, gt, 2, area) == pytest.approx([1 / 4, 2 / 5])
    assert mean_iou(pred, gt, 3) == pytest.approx((0.5 + 2 / 3) / 2)  # class 2 is absent
