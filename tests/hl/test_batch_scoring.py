"""`hl batch` scoring: IoU at p >= 0.5 against ground-truth labels, worked out by hand on a tiny strip."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hl.batch.results import region_means
from hl.batch.scoring import label_id, labelling_iou, region_iou
from hl.errors import InputError

#   3 ---- 4 ---- 5      two unit squares, each cut into two triangles:
#   | f1 / | f3 / |      faces 0, 1 form the left square (part 0),
#   |  / f0|  / f2|      faces 2, 3 the right one (part 1)
#   0 ---- 1 ---- 2
F = np.array([[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]])
FACE_TRUTH = np.array([0, 0, 1, 1])
VERTEX_TRUTH = np.array([0, 1, 1, 0, 1, 1])  # vertex part: x >= 1


def test_probabilities_derived_from_face_truth_score_one():
    # p at a vertex = share of its faces in part 1: v0 0, v1 2/3, v2 1, v3 0, v4 1/3, v5 1.
    # Face means: f0 1/3, f1 1/9, f2 8/9, f3 2/3 -> predicted {f2, f3} == part 1 -> IoU 1.
    p = np.array([0, 2 / 3, 1, 0, 1 / 3, 1])
    assert region_iou(p, F, FACE_TRUTH, 1) == 1.0
    # For part 0 the same maps flipped (1 - p): face means 2/3, 8/9, 1/9, 1/3 -> {f0, f1} -> IoU 1.
    assert region_iou(1 - p, F, FACE_TRUTH, 0) == 1.0


def test_face_iou_by_hand():
    # p = 1 where x >= 1 (v1, v2, v4, v5): face means f0 2/3, f1 1/3, f2 1, f3 1 -> predicted {f0, f2, f3};
    # part 1 is {f2, f3}: intersection 2, union 3.
    p = np.array([0, 1, 1, 0, 1, 1], dtype=np.float32)
    assert region_iou(p, F, FACE_TRUTH, 1) == pytest.approx(2 / 3)
    # part 0 is {f0, f1}: intersection {f0} = 1, union {f0, f1, f2, f3} = 4.
    assert region_iou(p, F, FACE_TRUTH, 0) == pytest.approx(1 / 4)


def test_vertex_iou_by_hand():
    # 6 labels for 6 vertices and 4 faces: per-vertex truth. Predicted {v1, v2, v5} (p >= 0.5; 0.5 counts),
    # part 1 is {v1, v2, v4, v5}: intersection 3, union 4.
    p = np.array([0.0, 0.5, 1.0, 0.2, 0.49, 0.9])
    assert region_iou(p, F, VERTEX_TRUTH, 1) == pytest.approx(3 / 4)


def test_absent_part_and_empty_region_is_undefined():
    assert math.isnan(region_iou(np.zeros(6), F, FACE_TRUTH, 7))
    assert region_iou(np.ones(6), F, FACE_TRUTH, 7) == 0.0


def test_segmentation_classes_are_scored_per_face():
    face_labels = np.array([1, 1, 0, 1])  # class 1 on f0, f1, f3
    vertex_labels = np.zeros(6, dtype=np.int64)
    assert labelling_iou(face_labels, vertex_labels, 1, FACE_TRUTH, 0) == pytest.approx(2 / 3)


def test_labels_that_fit_neither_faces_nor_vertices_are_refused():
    with pytest.raises(InputError, match="5 labels, but the mesh has 4 faces and 6 vertices"):
        region_iou(np.zeros(6), F, np.zeros(5, dtype=np.int64), 0)


def test_part_names_come_from_label_names_json(tmp_path):
    truth = tmp_path / "model.face_labels.txt"
    truth.write_text("0\n1\n")
    assert label_id("3", truth) == 3
    with pytest.raises(InputError, match="no label_names.json beside"):
        label_id("wing", truth)
    (tmp_path / "label_names.json").write_text(json.dumps({"0": "body", "1": "Wing"}))
    assert label_id("wing", truth) == 1
    with pytest.raises(InputError, match=r"parts: 0 body, 1 Wing"):
        label_id("tail", truth)


def test_mean_per_region_name_over_done_jobs():
    def row(status, **ious):
        return {"status": status, "scores": {"regions": {r: {"iou": v} for r, v in ious.items()}}}

    rows = [row("done", wing=0.5, body=0.2), row("done", wing=0.25), row("failed", wing=1.0),
            row("done", wing=None, body=0.4), {"status": "done"}]
    means = region_means(rows)
    assert [m["region"] for m in means] == ["body", "wing"]
    assert means[0]["jobs"] == 2 and means[0]["mean_iou"] == pytest.approx(0.3)
    assert means[1]["jobs"] == 2 and means[1]["mean_iou"] == pytest.approx(0.375)
