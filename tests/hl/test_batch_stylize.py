"""`hl batch` runs stylize jobs (rows with a prompt, optionally within a region) as `hl stylize` does."""

import csv
import io
import json
import os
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


def test_rows_that_share_a_mesh_and_region_read_them_once_and_a_rewritten_region_again(inputs, tmp_path, monkeypatch):
    import hl.mesh
    import hl.stylize.within
    from hl.batch.kinds import get_kind
    from hl.batch.store import job_settings
    from hl.batch.jobs import load_jobs

    reads = {"mesh": 0, "region": 0}
    load_mesh, resolve_within = hl.mesh.load_mesh, hl.stylize.within.resolve_within

    def counting_load_mesh(*args, **kwargs):
        reads["mesh"] += 1
        return load_mesh(*args, **kwargs)

    def counting_resolve_within(*args, **kwargs):
        reads["region"] += 1
        return resolve_within(*args, **kwargs)

    monkeypatch.setattr(hl.mesh, "load_mesh", counting_load_mesh)
    monkeypatch.setattr(hl.stylize.within, "resolve_within", counting_resolve_within)
    shutil.copy(inputs / "ball.obj", tmp_path / "ball.obj")
    top = np.load(inputs / "top.npy")
    np.save(tmp_path / "top.npy", top)
    (tmp_path / "jobs.csv").write_text("id,mesh,prompt,within\n" + "".join(
        f"j{i},ball.obj,a ball made of style {i},top.npy\n" for i in range(3)))
    kind = get_kind("stylize")
    jobs = load_jobs(tmp_path / "jobs.csv")
    settings = [job_settings(job, "sha") for job in jobs]
    files = [kind.files(job)["within.npy"] for job in jobs]
    assert reads == {"mesh": 1, "region": 1}
    assert np.array_equal(np.load(io.BytesIO(files[0])), top) and len(set(files)) == 1
    assert len({json.dumps(s["files_sha256"]) for s in settings}) == 1

    np.save(tmp_path / "top.npy", 1 - top)  # the same file, the same size, other values
    stat = (tmp_path / "top.npy").stat()
    os.utime(tmp_path / "top.npy", ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))  # past a coarse clock's tick
    again = load_jobs(tmp_path / "jobs.csv")[0]
    assert np.array_equal(np.load(io.BytesIO(kind.files(again)["within.npy"])), 1 - top)
    assert job_settings(again, "sha")["files_sha256"] != settings[0]["files_sha256"]
    assert reads == {"mesh": 1, "region": 2}  # the mesh did not change


def test_the_driver_does_not_repeat_a_meshs_notes_the_jobs_log_has_them(inputs, tmp_path, capfd):
    ball = trimesh.load(inputs / "ball.obj", process=False)
    noted = tmp_path / "noted.obj"  # one vertex that no face uses: load_mesh notes it
    noted.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in [*ball.vertices, (5.0, 5.0, 5.0)])
                     + "".join(f"f {a} {b} {c}\n" for a, b, c in ball.faces + 1))
    np.save(tmp_path / "all.npy", np.ones(len(ball.vertices) + 1, np.float32))
    (tmp_path / "jobs.csv").write_text("id,mesh,prompt,within,preset\n"
                                       "a,noted.obj,a ball made of wood,all.npy,fast\n"
                                       "b,noted.obj,a ball made of moss,all.npy,fast\n")
    root = tmp_path / "out"
    capfd.readouterr()
    assert hl_main(["batch", str(tmp_path / "jobs.csv"), "-o", str(root), "--workers", "1", *TINY]) == 0
    assert "used by no face" not in capfd.readouterr().err
    for job in ("a", "b"):
        assert (root / job / "batch.log").read_text().count("1 vertex used by no face") == 1, job
