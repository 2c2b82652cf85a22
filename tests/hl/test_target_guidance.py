"""TargetGuidance: the field + renderer + views + optimiser localise a region from a 2D signal."""

import numpy as np
import pytest

import hl
from hl.guidance import TargetGuidance

from ..conftest import shared_data


def fit_target(V, F, target, iterations=250, budget=2048, resolution=112, up="y", lr=2e-3):
    config = hl.preset("paper")
    config.up = up
    config.optim.iterations = iterations
    config.optim.lr = lr
    config.optim.field_budget = budget
    config.views.bank_size = 64
    config.views.primary_view = (0.0, 0.0)
    config.render.resolution = resolution
    result = hl.highlight((V, F), config=config, guidance=TargetGuidance(target), progress=False)
    return result


def iou(a, b):
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_recovers_a_region_on_a_generated_shape():
    import trimesh

    m = trimesh.creation.capsule(height=1.2, radius=0.4, count=[24, 24])
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    target = (V[:, 2] > 0.35).astype(np.float32)  # one end cap and a bit of the side
    result = fit_target(V, F, target, up="z")
    assert iou(result.mask, target > 0.5) >= 0.90


@pytest.mark.slow
@pytest.mark.parametrize("mesh_id,part", [("1", None), ("model61", 1)])
def test_recovers_ground_truth_parts(mesh_id, part):
    """PSB Human (largest labelled part other than the torso) and an airplane's wings (label 1)."""
    if part is None:
        folder = shared_data("labelled", "psb", "Human")
        mesh = hl.load_mesh(folder / f"{mesh_id}.off")
        labels = _psb_labels(folder, mesh_id)
    else:
        folder = shared_data("labelled", "airplanes")
        mesh = hl.load_mesh(folder / f"{mesh_id}.off")
        labels = np.loadtxt(folder / f"{mesh_id}.face_labels.txt", dtype=np.int64)
    if part is None:
        counts = np.bincount(labels)
        part = int(np.argsort(counts)[-2])
    target = face_part_to_vertices(mesh.F, labels == part, len(mesh.V))
    result = fit_target(mesh.V, mesh.F, target, iterations=300, resolution=128)
    assert iou(result.mask, target > 0.5) >= 0.90


def face_part_to_vertices(F, face_mask, n):
    """A vertex is in the part when most of its faces are."""
    inside = np.zeros(n)
    total = np.zeros(n)
    np.add.at(inside, F.ravel(), np.repeat(face_mask.astype(float), 3))
    np.add.at(total, F.ravel(), 1)
    return (inside / np.maximum(total, 1) >= 0.5).astype(np.float32)


def _psb_labels(folder, mesh_id):
    import gzip

    seg = sorted((folder / "seg_benchmark_human" / mesh_id).glob(f"{mesh_id}_*.seg.gz")) if (
        folder / "seg_benchmark_human").exists() else sorted(folder.glob(f"**/{mesh_id}_*.seg*"))
    if not seg:
        pytest.skip("no PSB segmentation files found")
    opener = gzip.open if seg[0].suffix == ".gz" else open
    with opener(seg[0], "rt") as f:
        return np.array([int(x) for x in f.read().split()], dtype=np.int64)
