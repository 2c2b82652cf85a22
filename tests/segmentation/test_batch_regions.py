"""`hl batch` regions jobs: exactly what `hl-segment --regions` writes, scored per class, resumable per region."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from hl.cli import main as hl_main
from segmentation.cli import main as segment_main

TINY = ["--clip", "hl-tiny:random", "--iterations", "3", "--bank-size", "16", "--primary-view", "20,10",
        "--device", "cpu", "--no-progress", "--threads", "1"]
#: Files with wall-clock times in them (a run's log and checkpoint); the rest must match (labels.json: but its time).
TIMED = ("log.csv", "checkpoint.safetensors")
SEGMENTATION_OUTPUTS = ("labels.npy", "vertex_labels.npy", "labels.json", "segmentation.ply", "parts", "renders")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(folder, batch ROOT, hl-segment reference) for one two-region job on a small sphere."""
    import trimesh

    folder = tmp_path_factory.mktemp("regions")
    ball = trimesh.creation.icosphere(subdivisions=2)
    ball.export(folder / "ball.obj")
    face_truth = (ball.triangles_center[:, 1] > 0).astype(int)  # 1 = upper half
    (folder / "ball.faces.txt").write_text("\n".join(map(str, face_truth)) + "\n")
    (folder / "jobs.csv").write_text("id,mesh,object,regions,truth,truth_label\n"
                                     "seg,ball.obj,ball,top;bottom,ball.faces.txt,1;0\n")
    threads = torch.get_num_threads()
    try:
        code = hl_main(["batch", str(folder / "jobs.csv"), "-o", str(folder / "out"), "--workers", "1", *TINY])
        assert code == 0
        assert segment_main([str(folder / "ball.obj"), "--object", "ball", "--regions", "top", "bottom",
                             "-o", str(folder / "reference"), *TINY]) == 0
    finally:
        torch.set_num_threads(threads)
    return folder, folder / "out", folder / "reference"


def _compare(job: Path, reference: Path) -> None:
    names = sorted(p.relative_to(reference).as_posix() for p in reference.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(job).as_posix() for p in job.rglob("*")
                           if p.is_file() and p.name not in ("batch.json", "batch.log"))
    for name in names:
        if name.split("/")[-1] in TIMED:
            continue
        ours, theirs = (job / name).read_bytes(), (reference / name).read_bytes()
        if name == "labels.json":  # names each run's folder (written elsewhere) and the graph cut's wall time
            ours, theirs = (json.loads(ours.replace(str(job).encode(), str(reference).encode())), json.loads(theirs))
            assert ours["graph_cut"].pop("seconds") >= 0 and theirs["graph_cut"].pop("seconds") >= 0
        assert ours == theirs, name


def test_regions_job_writes_what_hl_segment_writes(runs):
    _, root, reference = runs
    _compare(root / "seg", reference)
    labels = json.loads((root / "seg" / "labels.json").read_text())
    assert labels["sources"] == {"top": str(root / "seg" / "runs" / "top"),
                                 "bottom": str(root / "seg" / "runs" / "bottom")}


def test_regions_job_is_scored_per_class(runs):
    folder, root, _ = runs
    row = json.loads((root / "results.jsonl").read_text().splitlines()[0])
    assert (row["kind"], row["status"], row["iterations"], row["region_share"]) == ("regions", "done", 6, None)
    assert set(row["details"]["area_share"]) == {"top", "bottom"}
    truth = np.loadtxt(folder / "ball.faces.txt", dtype=int)
    labels = np.load(root / "seg" / "labels.npy")
    p_top = np.load(root / "seg" / "runs" / "top" / "probabilities.npy")
    import trimesh

    faces = trimesh.load(folder / "ball.obj", process=False).faces
    for k, (region, part) in enumerate((("top", 1), ("bottom", 0))):
        cut = labels == k
        assert row["scores"]["regions"][region]["cut_iou"] == pytest.approx(
            (cut & (truth == part)).sum() / (cut | (truth == part)).sum())
    predicted = p_top[faces].mean(axis=1) >= 0.5
    assert row["scores"]["regions"]["top"]["iou"] == pytest.approx(
        (predicted & (truth == 1)).sum() / (predicted | (truth == 1)).sum())


def test_an_interrupted_regions_job_keeps_its_finished_regions(runs, tmp_path):
    folder, root, reference = runs
    root2 = tmp_path / "out"
    shutil.copytree(root, root2)
    job = root2 / "seg"
    shutil.rmtree(job / "runs" / "bottom")  # as if stopped before its second region
    for name in SEGMENTATION_OUTPUTS:
        shutil.rmtree(job / name) if (job / name).is_dir() else (job / name).unlink()
    record = json.loads((job / "batch.json").read_text())
    (job / "batch.json").write_text(json.dumps({**record, "status": "interrupted"}))
    top_log = (job / "runs" / "top" / "log.csv").read_bytes()  # holds wall times: only equal if not re-run
    threads = torch.get_num_threads()
    try:
        assert hl_main(["batch", str(folder / "jobs.csv"), "-o", str(root2), "--workers", "1", *TINY]) == 0
    finally:
        torch.set_num_threads(threads)
    assert (job / "runs" / "top" / "log.csv").read_bytes() == top_log
    assert json.loads((job / "batch.json").read_text())["status"] == "done"
    for name in ("labels.npy", "segmentation.ply", "runs/bottom/probabilities.npy"):
        assert (job / name).read_bytes() == (reference / name).read_bytes(), name
