"""Scores of a per-face labelling against a ground-truth labelling.

* Named labels (same ids mean the same part): per-class IoU and mIoU.
* Unnamed labels (e.g. the Princeton Segmentation Benchmark, whose segment
  ids mean nothing and differ between annotators): the Rand index of Chen,
  Golovinskiy & Funkhouser 2009 (share of face pairs on which two
  segmentations agree about "same part" vs "different parts"; the paper
  reports 1 - RI), and mIoU after matching predicted parts to ground-truth
  segments one-to-one with the Hungarian algorithm.

IoU is measured over surface area when face areas are given (independent of
how finely each part is meshed), else over face counts.
"""

from __future__ import annotations

import numpy as np


def _weights(n: int, area) -> np.ndarray:
    return np.ones(n) if area is None else np.asarray(area, dtype=np.float64)


def _relabel(labels: np.ndarray) -> tuple[np.ndarray, int]:
    ids, inverse = np.unique(np.asarray(labels), return_inverse=True)
    return inverse.astype(np.int64), len(ids)


def contingency(pred: np.ndarray, gt: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """(P, G) float64 table: total weight of faces with predicted part i and ground-truth segment j.

    Labels are compacted first (``np.unique`` order).
    """
    a, na = _relabel(pred)
    b, nb = _relabel(gt)
    w = _weights(len(a), weights)
    return np.bincount(a * nb + b, weights=w, minlength=na * nb).reshape(na, nb)


def per_class_iou(pred: np.ndarray, gt: np.ndarray, n_classes: int, area=None) -> np.ndarray:
    """IoU of each named class.

    Parameters
    ----------
    pred, gt : (m,) int
        Class ids in [0, n_classes).
    n_classes : int
    area : (m,) float, optional
        Face areas (default: count faces).

    Returns
    -------
    (n_classes,) float64
        NaN for a class that is in neither labelling.
    """
    pred, gt = np.asarray(pred, dtype=np.int64), np.asarray(gt, dtype=np.int64)
    w = _weights(len(gt), area)
    table = np.bincount(pred * n_classes + gt, weights=w, minlength=n_classes * n_classes).reshape(n_classes, n_classes)
    inter = np.diag(table)
    union = table.sum(axis=0) + table.sum(axis=1) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, np.nan)


def mean_iou(pred: np.ndarray, gt: np.ndarray, n_classes: int, area=None) -> float:
    """Mean IoU over the classes present in the ground truth."""
    iou = per_class_iou(pred, gt, n_classes, area)
    present = np.bincount(np.asarray(gt, dtype=np.int64), minlength=n_classes) > 0
    return float(np.nanmean(np.where(present, iou, np.nan)))


def rand_index(a: np.ndarray, b: np.ndarray, weights=None) -> float:
    """Rand index of two labellings of the same faces (1 = identical partitions).

    The share of face pairs {i, j} on which both agree: same segment in both
    or different segments in both (Chen et al. 2009, eq. 4; they report
    ``1 - RI``). With ``weights`` a pair counts ``w_i * w_j``.

    Parameters
    ----------
    a, b : (m,) int
    weights : (m,) float, optional

    Returns
    -------
    float in [0, 1]
    """
    w = _weights(len(np.asarray(a)), weights)
    table = contingency(a, b, w)
    sq = contingency(a, b, w * w)  # self-pairs to subtract

    def pairs(x, x2):  # weight of unordered pairs of distinct faces within groups
        return 0.5 * (np.sum(x * x) - np.sum(x2))

    total = pairs(np.array([w.sum()]), np.array([np.sum(w * w)]))
    if total <= 0:
        return 1.0
    both = pairs(table.ravel(), sq.ravel())
    in_a = pairs(table.sum(axis=1), sq.sum(axis=1))
    in_b = pairs(table.sum(axis=0), sq.sum(axis=0))
    agree = total + 2 * both - in_a - in_b
    return float(agree / total)


def hungarian_miou(pred: np.ndarray, gt: np.ndarray, area=None) -> float:
    """mIoU after matching predicted parts to ground-truth segments one-to-one.

    The matching maximises the total IoU (``scipy.optimize.linear_sum_assignment``);
    ground-truth segments left without a predicted part score 0.

    Returns
    -------
    float in [0, 1], the mean over ground-truth segments.
    """
    from scipy.optimize import linear_sum_assignment

    table = contingency(pred, gt, _weights(len(np.asarray(gt)), area))
    union = table.sum(axis=1)[:, None] + table.sum(axis=0)[None, :] - table
    iou = np.where(union > 0, table / np.where(union > 0, union, 1), 0.0)
    rows, cols = linear_sum_assignment(iou, maximize=True)
    return float(iou[rows, cols].sum() / table.shape[1])
