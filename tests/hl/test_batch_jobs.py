"""`hl batch`: reading and validating JOBS files, and the command's bad-input cases (nothing runs)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from hl.batch.cli import add_arguments
from hl.batch.jobs import load_jobs
from hl.cli import main as hl_main
from hl.errors import InputError


def _defaults(*argv) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(["jobs.csv", "-o", "out", *argv])


@pytest.fixture
def folder(tmp_path):
    """A folder with two small meshes, a face-label file and its label names."""
    import trimesh

    data = tmp_path / "data"
    data.mkdir()
    trimesh.creation.icosphere(subdivisions=1).export(data / "ball.obj")
    trimesh.creation.box().export(data / "box.off")
    n_faces = len(trimesh.creation.icosphere(subdivisions=1).faces)
    (data / "ball.labels.txt").write_text("\n".join(str(k % 3) for k in range(n_faces)) + "\n")
    (data / "label_names.json").write_text(json.dumps({"0": "cap", "1": "belt", "2": "base"}))
    return tmp_path


def _write(folder, name, text):
    path = folder / name
    path.write_text(text)
    return path


def test_csv_rows_become_jobs(folder, monkeypatch):
    path = _write(folder, "jobs.csv",
                  "mesh,object,region,regions,seed,iterations,primary_view,truth,truth_label,id\n"
                  "data/ball.obj,ball,top,,3,7,\"30,10\",data/ball.labels.txt,belt,\n"
                  "\n"
                  "data/box.off,box,,lid; side ;bottom,,,,data/ball.labels.txt,0;1;2,box-parts\n")
    monkeypatch.chdir(folder / "data")  # mesh paths are relative to the JOBS file, not the working folder
    first, second = load_jobs(path, _defaults("--iterations", "5", "--clip", "hl-tiny:random"))
    assert (first.row, first.id, first.kind, first.regions) == (2, "ball-top", "highlight", ["top"])
    assert first.mesh == (folder / "data" / "ball.obj").resolve()
    assert (first.config.optim.seed, first.config.optim.iterations, first.config.clip) == (3, 7, "hl-tiny:random")
    assert first.config.views.primary_view == pytest.approx((math.radians(30), math.radians(10)))
    assert first.config.prompt == "A 3D render of a gray ball with highlighted top"
    assert first.truth_labels == [1]  # 'belt' looked up in label_names.json
    assert (second.row, second.id, second.kind) == (4, "box-parts", "regions")
    assert second.regions == ["lid", "side", "bottom"]
    assert (second.config.optim.seed, second.config.optim.iterations) == (0, 5)  # command-line defaults
    assert second.truth_labels == [0, 1, 2]


def test_jsonl_rows_take_native_values(folder):
    path = _write(folder, "jobs.jsonl",
                  json.dumps({"mesh": "data/ball.obj", "object": "ball", "regions": ["a", "b"], "seed": 4,
                              "primary_view": [90, -20], "preset": "fast", "up": "z"}) + "\n\n"
                  + json.dumps({"mesh": str(folder / "data" / "box.off"), "object": "box", "region": "lid"}) + "\n")
    first, second = load_jobs(path, _defaults())
    assert (first.row, first.kind, first.regions, first.config.optim.seed) == (1, "regions", ["a", "b"], 4)
    assert first.config.optim.iterations == 500 and first.config.up == "z"  # the fast preset
    assert first.config.views.primary_view == pytest.approx((math.pi / 2, math.radians(-20)))
    assert (second.row, second.id, second.config.optim.iterations) == (3, "box-lid", 2500)


HEADER = "mesh,object,region\n"
GOOD = "data/ball.obj,ball,top\n"


@pytest.mark.parametrize("name, text, expected", [
    ("jobs.csv", "mesh,object,regoin\n" + GOOD, "row 1: unknown column 'regoin' (did you mean 'region'?"),
    ("jobs.csv", HEADER + GOOD + "data/nothing.obj,ball,top\n", "row 3: mesh "),
    ("jobs.csv", HEADER + GOOD + "data/ball.obj,ball,top\n", "row 3: id 'ball-top' is also row 2's"),
    ("jobs.csv", "id," + HEADER + "A," + GOOD + "a,data/box.off,box,lid\n", "row 3: id 'a' is also row 2's"),
    ("jobs.csv", "mesh,object,region,regions\ndata/ball.obj,ball,top,a;b\n", "row 2: give either region"),
    ("jobs.csv", "mesh,object\ndata/ball.obj,ball\n", "row 2: give either region"),
    ("jobs.csv", "mesh,region\ndata/ball.obj,top\n", "row 2: no object"),
    ("jobs.csv", "mesh,object,region,seed\n" + GOOD.strip() + ",x1\n", "row 2: seed: expected an integer"),
    ("jobs.csv", "mesh,object,region,iterations\n" + GOOD.strip() + ",-1\n", "row 2: iterations must be >= 0"),
    ("jobs.csv", "mesh,object,region,up\n" + GOOD.strip() + ",w\n", "row 2: up 'w'"),
    ("jobs.csv", "mesh,object,region,preset\n" + GOOD.strip() + ",slow\n", "row 2: unknown preset 'slow'"),
    ("jobs.csv", "mesh,object,region,primary_view\n" + GOOD.strip() + ",north\n", "row 2: primary_view 'north'"),
    ("jobs.csv", "mesh,object,regions\ndata/ball.obj,ball,a;a\n", "row 2: class name 'a' given twice"),
    ("jobs.csv", "mesh,object,regions\ndata/ball.obj,ball,a;;b\n", "row 2: regions: empty item"),
    ("jobs.csv", "id," + HEADER + "../x," + GOOD, "row 2: id '../x'"),
    ("jobs.csv", "id," + HEADER + "results.csv," + GOOD, "row 2: id 'results.csv' is the name of a file"),
    ("jobs.csv", HEADER + GOOD + "data/ball.obj,ball,top,extra\n", "row 3: 4 cells but the header names 3"),
    ("jobs.csv", "mesh,object,region,truth\n" + GOOD.strip() + ",data/ball.labels.txt\n",
     "row 2: truth and truth_label go together"),
    ("jobs.csv", "mesh,object,region,truth,truth_label\n" + GOOD.strip() + ",data/ball.labels.txt,wing\n",
     "row 2: truth_label 'wing': no part of that name"),
    ("jobs.csv", "mesh,object,region,truth,truth_label\n" + GOOD.strip() + ",data/missing.txt,1\n",
     "row 2: truth "),
    ("jobs.csv", "mesh,object,regions,truth,truth_label\ndata/ball.obj,ball,a;b,data/ball.labels.txt,1\n",
     "row 2: truth_label names 1 parts for 2 regions"),
    ("jobs.csv", "mesh,object,region\n", "no jobs in the file"),
    ("jobs.jsonl", '{"mesh": "data/ball.obj", "object": "ball", "region": "top"}\n{"mesh": \n', "row 2: not valid JSON"),
    ("jobs.jsonl", '{"mesh": "data/ball.obj", "object": "ball", "region": "top", "colour": 1}\n',
     "row 1: unknown column 'colour'"),
    ("jobs.jsonl", '["data/ball.obj", "ball", "top"]\n', "row 1: expected a JSON object"),
    ("jobs.jsonl", '{"mesh": "data/ball.obj", "object": "ball", "region": "top", "seed": 1.5}\n',
     "row 1: seed: expected an integer"),
    ("jobs.txt", HEADER + GOOD, "must be a .csv or .jsonl file"),
])
def test_bad_jobs_files_name_the_row(folder, name, text, expected):
    path = _write(folder, name, text)
    with pytest.raises(InputError) as error:
        load_jobs(path, _defaults())
    assert expected in str(error.value)
    assert str(path) in str(error.value)


def test_unsupported_mesh_files_are_caught_before_work(folder):
    (folder / "data" / "ball.gltf").write_text("{}")
    (folder / "data" / "notes.txt").write_text("a mesh?")
    for mesh, expected in (("ball.gltf", "convert it to .glb"), ("notes.txt", "unsupported mesh format")):
        path = _write(folder, "jobs.csv", f"{HEADER}data/{mesh},ball,top\n")
        with pytest.raises(InputError, match="row 2: "):
            load_jobs(path, _defaults())
        with pytest.raises(InputError, match=expected):
            load_jobs(path, _defaults())


def _batch(capsys, *argv) -> tuple[int, str, str]:
    code = hl_main(["batch", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def test_command_reports_a_bad_row_in_one_line_and_writes_nothing(folder, capsys):
    path = _write(folder, "jobs.csv", HEADER + GOOD + "data/missing.obj,ball,top\n")
    code, _, err = _batch(capsys, path, "-o", folder / "out")
    assert code == 2
    assert err.startswith("hl: error: ") and err.count("\n") == 1 and "row 3" in err
    assert not (folder / "out").exists()


def test_dry_run_prints_the_plan_and_writes_nothing(folder, capsys):
    path = _write(folder, "jobs.csv", "id,mesh,object,region,regions,seed\n"
                                      "one,data/ball.obj,ball,top,,5\ntwo,data/box.off,box,,lid;side,\n")
    code, out, _ = _batch(capsys, path, "-o", folder / "out", "--dry-run", "--workers", "2", "--threads", "1")
    assert code == 0
    assert "2 jobs" in out and "2 to run" in out and "2 worker processes x 1 torch thread" in out
    lines = [line for line in out.splitlines() if line.startswith("| ")]
    assert "| 2   | one " in lines[1] and "highlight" in lines[1] and "| 5    |" in lines[1]
    assert "| 3   | two " in lines[2] and "regions" in lines[2] and "lid; side" in lines[2]
    assert not (folder / "out").exists()


@pytest.mark.parametrize("argv, expected", [
    (["--gpus-per-job", "0.5"], "--gpus-per-job is a Ray resource request"),
    (["--ray", "--workers", "2"], "--workers sizes the local engine"),
    (["--workers", "many"], "--workers 'many'"),
    (["--retries", "-1"], "--retries must lie in [0, 100]"),
    (["--threads", "0"], "--threads must lie in [1, 1024]"),
])
def test_engine_options_are_checked(folder, capsys, argv, expected):
    path = _write(folder, "jobs.csv", HEADER + GOOD)
    code, _, err = _batch(capsys, path, "-o", folder / "out", *argv)
    assert code == 2 and expected in err


def test_ray_without_ray_installed_says_how_to_install(folder, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    path = _write(folder, "jobs.csv", HEADER + GOOD)
    code, _, err = _batch(capsys, path, "-o", folder / "out", "--ray")
    assert code == 2
    assert 'pip install -e ".[ray]"' in err and err.count("\n") == 1


def test_root_folders_not_made_by_hl_batch_are_refused(folder, capsys):
    path = _write(folder, "jobs.csv", HEADER + GOOD)
    (folder / "out" / "ball-top").mkdir(parents=True)
    (folder / "out" / "ball-top" / "mine.txt").write_text("a user's file")
    code, _, err = _batch(capsys, path, "-o", folder / "out")
    assert code == 2 and "ball-top: was not made by hl batch" in err
    assert (folder / "out" / "ball-top" / "mine.txt").read_text() == "a user's file"


def _record_done(folder, job, settings):
    from hl.batch.store import FORMAT

    (folder / "out" / job.id).mkdir(parents=True)
    (folder / "out" / job.id / "batch.json").write_text(json.dumps(
        {"format": FORMAT, "status": "done", "settings": settings}))


def test_a_finished_job_with_other_settings_is_refused(folder, capsys):
    from hl.batch.runner import _sha256
    from hl.batch.store import job_settings

    path = _write(folder, "jobs.csv", "mesh,object,region,iterations\n" + GOOD.strip() + ",5\n")
    job = load_jobs(path, _defaults())[0]
    settings = job_settings(job, _sha256(job.mesh))
    settings["config"]["optim"]["iterations"] = 4  # as if made by an earlier JOBS row
    _record_done(folder, job, settings)
    code, _, err = _batch(capsys, path, "-o", folder / "out", "--dry-run")
    assert code == 2 and "row 2: " in err and "config.optim.iterations differ" in err


@pytest.mark.parametrize("precision, refused", [("fp32", False), ("auto", True)])
def test_a_setting_the_record_predates_counts_as_what_its_runs_computed(folder, capsys, precision, refused):
    from hl.batch.runner import _sha256
    from hl.batch.store import job_settings

    path = _write(folder, "jobs.csv", HEADER + GOOD)
    job = load_jobs(path, _defaults("--precision", precision))[0]
    settings = job_settings(job, _sha256(job.mesh))
    del settings["config"]["precision"]  # written before the setting existed: those runs computed in fp32
    del settings["config"]["field"]["width"]  # as if added later, with the default these runs had
    del settings["extra"], settings["files_sha256"]  # not kept before: a highlight job has neither
    _record_done(folder, job, settings)
    code, out, err = _batch(capsys, path, "-o", folder / "out", "--precision", precision, "--dry-run")
    if refused:  # auto may pick bf16: not what the record's run computed
        assert code == 2 and "config.precision differ" in err and "width" not in err
    else:
        assert code == 0 and "1 to skip" in out, (out, err)


def test_a_record_with_a_setting_this_version_does_not_know_is_refused(folder, capsys):
    from hl.batch.runner import _sha256
    from hl.batch.store import job_settings

    path = _write(folder, "jobs.csv", HEADER + GOOD)
    job = load_jobs(path, _defaults())[0]
    settings = job_settings(job, _sha256(job.mesh))
    settings["config"]["field"]["skips"] = True  # from a later version of hl
    _record_done(folder, job, settings)
    code, _, err = _batch(capsys, path, "-o", folder / "out", "--dry-run")
    assert code == 2 and "config.field.skips differ" in err


def test_threads_and_device_are_not_part_of_a_jobs_identity(folder):
    from hl.batch.store import differences, job_settings

    path = _write(folder, "jobs.csv", HEADER + GOOD)
    a = load_jobs(path, _defaults("--threads", "1"))[0]
    b = load_jobs(path, _defaults("--threads", "2", "--device", "cpu", "--seed", "1"))[0]
    assert differences(job_settings(a, "x"), job_settings(b, "x")) == ["config.optim.seed"]
    assert differences(job_settings(a, "x"), job_settings(a, "y")) == ["mesh_sha256"]


def test_label_files_in_every_format(tmp_path):
    import gzip

    from hl.batch.scoring import read_labels

    labels = np.array([0, 2, 1, 1])
    (tmp_path / "a.txt").write_text("0\n2\n1\n1\n")
    (tmp_path / "b.seg.gz").write_bytes(gzip.compress(b"0 2\n1 1\n"))
    np.save(tmp_path / "c.npy", labels)
    for name in ("a.txt", "b.seg.gz", "c.npy"):
        assert np.array_equal(read_labels(tmp_path / name), labels)
    (tmp_path / "d.txt").write_text("0\n1.5\n")
    with pytest.raises(InputError, match="label 2 is '1.5', expected an integer"):
        read_labels(tmp_path / "d.txt")
    np.save(tmp_path / "e.npy", labels.astype(np.float32))
    with pytest.raises(InputError, match="expected a 1-D integer array"):
        read_labels(tmp_path / "e.npy")


def test_airplane_manifest_is_a_valid_jobs_file(tmp_path):
    import importlib.util

    from ..conftest import shared_data

    folder = shared_data("labelled", "airplanes")
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "make_airplane_jobs.py"
    spec = importlib.util.spec_from_file_location("make_airplane_jobs", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    names = json.loads((folder / "label_names.json").read_text())
    present = {m.stem: np.unique(np.loadtxt(m.with_suffix(".face_labels.txt"), dtype=int))
               for m in folder.glob("model*.off")}

    assert module.main(["-o", str(tmp_path / "parts.jsonl"), "--data", str(folder)]) == 0
    jobs = load_jobs(tmp_path / "parts.jsonl", _defaults())
    assert len(jobs) == sum(len(p) for p in present.values())
    wing = next(j for j in jobs if j.id == "model61-wing")
    assert (wing.kind, wing.object, wing.regions, wing.truth_labels) == ("highlight", "airplane", ["wing"], [1])
    assert names["1"] == "airplane_wing" and wing.config.up == "z"  # model61 is flattest along z

    assert module.main(["-o", str(tmp_path / "seg.jsonl"), "--data", str(folder), "--segmentation"]) == 0
    jobs = load_jobs(tmp_path / "seg.jsonl", _defaults())
    assert len(jobs) == len(present) and all(j.kind == "regions" for j in jobs)
    assert all(j.truth_labels == list(present[j.mesh.stem]) for j in jobs)


def test_hl_batch_help_imports_neither_torch_nor_ray():
    import subprocess

    code = ("import sys; from hl.cli import build_parser; build_parser().parse_known_args(['batch', 'x.csv']); "
            "print([m for m in ('torch', 'ray', 'segmentation') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
