"""`hl batch` runs stylize jobs (rows with a prompt, optionally within a region) as `hl stylize` does."""

import csv
import json
import shutil

import numpy as np
import pytest
import trimesh

from hl.cli import main as hl_main

TINY = ["--clip", "hl-tiny:random", "--iterations", "2", "--primary-view", "20,10", "--device", "cpu",
        "--threads", "1", "--no-progress"]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("batch-stylize")
    ball = trimesh.creation.icosphere(subdivisions=2)
    ball.export(folder / "ball.obj")
    np.save(folder / "top.npy", (ball.vertices[:, 1] > 0.3).astype(np.float32))
    np.save(folder / "short.npy", np.ones(10, np.float32))
    (folder / "jobs.csv").write_text("id,mesh,prompt,within,preset\n"
                                     "wood,ball.obj,a ball made of wood,,fast\n"
                                     "moss-top,ball.obj,a ball made of moss,top.npy,fast\n")
    (folder / "bad.csv").write_text("mesh,prompt,within\nball.obj,a ball made of moss,short.npy\n")
    return folder


def test_stylize_jobs_write_what_hl_stylize_writes(inputs, tmp_path):
    root = tmp_path / "out"
    assert hl_main(["batch", str(inputs / "jobs.csv"), "-o", str(root), "--workers", "1", *TINY]) == 0
    with open(root / "results.csv", newline="") as f:
        rows = {row["id"]: row for row in csv.DictReader(f)}
    assert {r["kind"] for r in rows.values()} == {"stylize"} and {r["status"] for r in rows.values()} == {"done"}
    assert rows["wood"]["iterations"] == "2"
    single = tmp_path / "single"
    assert hl_main(["stylize", str(inputs / "ball.obj"), "--prompt", "a ball made of wood", "--preset", "fast",
                    "-o", str(single), *TINY]) == 0
    for name in ("colors.npy", "displacement.npy"):
        assert np.array_equal(np.load(root / "wood" / name), np.load(single / name)), name
    record = json.loads((root / "wood" / "run.json").read_text())
    assert record["kind"] == "stylize" and record["mesh"] == str(inputs / "ball.obj")
    top = np.load(inputs / "top.npy") >= 0.5
    d = np.load(root / "moss-top" / "displacement.npy")
    assert np.all(d[~top] == 0) and np.any(d[top] != 0)
    assert json.loads((root / "moss-top" / "run.json").read_text())["within"]["mode"] == "soft"


def test_a_region_of_another_length_stops_the_batch_before_anything_runs(inputs, tmp_path, capsys):
    root = tmp_path / "out"
    assert hl_main(["batch", str(inputs / "bad.csv"), "-o", str(root), *TINY]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "row 2" in err[0] and "has 10 values but the mesh has 162 vertices" in err[0]
    assert not root.exists()


def test_a_finished_stylize_job_runs_again_when_its_prompt_or_region_changes_not_when_the_region_moves(inputs, tmp_path, capsys):
    root, region = tmp_path / "out", tmp_path / "top.npy"
    np.save(region, np.load(inputs / "top.npy"))
    (tmp_path / "a.csv").write_text(f"id,mesh,prompt,within,preset\nball,{inputs / 'ball.obj'},a ball made of wood,"
                                    f"{region},fast\n")
    assert hl_main(["batch", str(tmp_path / "a.csv"), "-o", str(root), "--workers", "1", *TINY]) == 0
    capsys.readouterr()
    assert hl_main(["batch", str(tmp_path / "a.csv"), "-o", str(root), "--dry-run", *TINY]) == 0
    assert "1 to skip" in capsys.readouterr().out
    changed = tmp_path / "b.csv"  # the same id, another prompt
    changed.write_text((tmp_path / "a.csv").read_text().replace("wood", "moss"))
    assert hl_main(["batch", str(changed), "-o", str(root), "--dry-run", *TINY]) == 2
    assert "(extra.prompt differ)" in capsys.readouterr().err
    moved = tmp_path / "regions" / "top.npy"  # the same region in another file: the same job, as for a moved mesh
    moved.parent.mkdir()
    shutil.copy(region, moved)
    (tmp_path / "c.csv").write_text((tmp_path / "a.csv").read_text().replace(str(region), str(moved)))
    assert hl_main(["batch", str(tmp_path / "c.csv"), "-o", str(root), "--dry-run", *TINY]) == 0
    assert "1 to skip" in capsys.readouterr().out
    record = json.loads((root / "ball" / "batch.json").read_text())
    record["settings"]["extra"]["within"] = str(region)  # records of stop 33 kept the path as well
    (root / "ball" / "batch.json").write_text(json.dumps(record))
    assert hl_main(["batch", str(tmp_path / "c.csv"), "-o", str(root), "--dry-run", *TINY]) == 0
    assert "1 to skip" in capsys.readouterr().out
    np.save(region, 1 - np.load(inputs / "top.npy"))  # the same row, another region in the same file
    assert hl_main(["batch", str(tmp_path / "a.csv"), "-o", str(root), "--dry-run", *TINY]) == 2
    assert "(files_sha256.within.npy differ)" in capsys.readouterr().err
