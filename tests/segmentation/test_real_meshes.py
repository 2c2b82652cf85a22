"""On real labelled meshes (../shared/data; skipped without it): the graph cut repairs degraded maps."""

import gzip
import json

import numpy as np

from segmentation import segment
from segmentation.metrics import hungarian_miou, mean_iou, rand_index

from ..conftest import shared_data


def maps_from_labels(V, F, labels, K):
    """Per-vertex share of incident face area in each class (what a perfect field gives)."""
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    P = np.zeros((len(V), K))
    for c in range(3):
        np.add.at(P, (F[:, c], labels), area)
    return P / P.sum(1, keepdims=True), area


def test_airplane_named_parts():
    from hl.mesh import load_mesh

    folder = shared_data("labelled", "airplanes")
    mesh = load_mesh(folder / "model61.off")
    gt = np.loadtxt(folder / "model61.face_labels.txt", dtype=np.int64)
    names = json.loads((folder / "label_names.json").read_text())
    K = len(names)
    P, area = maps_from_labels(mesh.V, mesh.F, gt, K)
    clean = segment(mesh.V, mesh.F, P)
    assert mean_iou(clean.labels, gt, K, area) >= mean_iou(clean.argmax, gt, K, area) - 0.01
    rng = np.random.default_rng(0)
    noisy = P.copy()
    flip = rng.random(P.shape) < 0.3
    noisy[flip] = 1 - noisy[flip]
    seg = segment(mesh.V, mesh.F, noisy, names=[names[str(k)] for k in range(K)])
    before, after = mean_iou(seg.argmax, gt, K, area), mean_iou(seg.labels, gt, K, area)
    assert after > 0.9 and after > before + 0.3


def test_psb_human_unnamed_segments():
    from hl.mesh import load_mesh

    folder = shared_data("labelled", "psb", "Human")
    mesh = load_mesh(folder / "1.off")
    with gzip.open(folder / "seg_benchmark_human" / "1" / "1_0.seg.gz", "rt") as f:
        gt = np.array(f.read().split(), dtype=np.int64)
    P, area = maps_from_labels(mesh.V, mesh.F, gt, gt.max() + 1)
    rng = np.random.default_rng(1)
    flip = rng.random(P.shape) < 0.2
    P[flip] = 1 - P[flip]
    seg = segment(mesh.V, mesh.F, P)
    assert rand_index(seg.labels, gt) > rand_index(seg.argmax, gt) + 0.05
    assert hungarian_miou(seg.labels, gt, area) > 0.9 > hungarian_miou(seg.argmax, gt, area)
