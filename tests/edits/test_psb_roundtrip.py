"""subdivide -> remesh -> transfer back keeps a labelled part (PSB Human, per-face labels)."""

import gzip

import numpy as np
import pytest

from edits import remesh, subdivide, transfer
from edits.region import bbox_diagonal
from tests.conftest import shared_data


def _part_region(mesh_id: str, which: str):
    from hl.mesh import load_mesh

    root = shared_data("labelled", "psb", "Human")
    mesh = load_mesh(root / f"{mesh_id}.off")
    with gzip.open(root / "seg_benchmark_human" / mesh_id / f"{mesh_id}_0.seg.gz", "rt") as f:
        labels = np.array([int(line) for line in f if line.strip()], dtype=np.int64)
    assert len(labels) == len(mesh.F)
    if which == "largest":
        part = np.bincount(labels).argmax()
    else:  # the part at the top of the (y-up) figure: the head
        top_vertex = np.argmax(mesh.V[:, 1])
        part = labels[np.flatnonzero((mesh.F == top_vertex).any(axis=1))[0]]
    region = np.zeros(len(mesh.V), dtype=bool)
    region[mesh.F[labels == part].ravel()] = True  # a vertex is in the part if one of its faces is
    return mesh, region


@pytest.mark.parametrize("mesh_id, which, method", [("1", "largest", "midpoint"), ("2", "top", "loop"),
                                                    ("3", "top", "midpoint")])
def test_roundtrip_keeps_the_part(mesh_id, which, method):
    from hl.highlighted_mesh import HighlightedMesh

    mesh, region = _part_region(mesh_id, which)
    hm = HighlightedMesh(mesh.V, mesh.F, region.astype(np.float32))
    edges = np.sort(mesh.F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    edge = np.median(np.linalg.norm(mesh.V[edges[:, 0]] - mesh.V[edges[:, 1]], axis=1))
    fine = subdivide(hm, 1, method)
    remeshed = remesh(fine, float(edge / bbox_diagonal(mesh.V)))
    assert len(remeshed.V) != len(mesh.V)
    back = transfer(remeshed, mesh.V, mesh.F)
    got = back.p >= 0.5
    iou = (got & region).sum() / (got | region).sum()
    assert iou >= 0.97, f"vertex IoU {iou:.4f}"
