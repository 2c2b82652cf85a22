"""hl view without a browser: reading what it shows, picking, cameras, export, live reload, refine, bad input.

The page itself is tested in a real browser in ``test_viewer_browser.py``.
"""

from __future__ import annotations

import hashlib
import math
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import trimesh

import hl
from hl.cli import main as hl_main
from hl.errors import InputError

pytest.importorskip("viser")


def _blob(folder: Path) -> Path:
    mesh = trimesh.creation.icosphere(subdivisions=3)
    mesh.vertices *= [1.0, 0.7, 0.5]
    path = folder / "blob.obj"
    mesh.export(path)
    return path


def _config(iterations: int):
    config = hl.preset("paper")
    config.optim.iterations = iterations
    config.optim.lr = 3e-3
    config.optim.checkpoint_every = 10
    config.optim.snapshot_every = 10
    config.views.bank_size = 16
    config.views.primary_view = (0.3, 0.2)
    config.render.resolution = 64
    return config


def _target(mesh_path: Path) -> np.ndarray:
    return (hl.load_mesh(mesh_path).V[:, 1] > 0.2).astype(np.float32)


def _tree_digest(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A finished TargetGuidance run on a small blob, an hl-edit output and an hl-segment folder made from it."""
    from edits.cli import main as edit_main
    from segmentation.cli import main as segment_main

    folder = tmp_path_factory.mktemp("viewer")
    mesh_path = _blob(folder)
    run = folder / "blob-top"
    hl.highlight(mesh_path, config=_config(30), guidance=hl.TargetGuidance(_target(mesh_path)), run_dir=run,
                 progress=False)
    assert edit_main(["extrude", str(mesh_path), "--run", str(run), "--distance", "0.02",
                      "-o", str(folder / "edited.ply")]) == 0
    p = np.load(run / "probabilities.npy")
    np.save(folder / "top.npy", p)
    np.save(folder / "bottom.npy", 1 - p)
    assert segment_main([str(mesh_path), "--probabilities", str(folder / "top.npy"), str(folder / "bottom.npy"),
                         "--names", "top", "bottom", "--no-render", "-o", str(folder / "seg")]) == 0
    return folder


# ----------------------------------------------------------------------------- reading

def test_reads_a_finished_run(work):
    from hl.viewer.items import RUN, load_item

    item = load_item(work / "blob-top")
    p = np.load(work / "blob-top" / "probabilities.npy")
    assert item.kind == RUN and item.status == "complete" and not item.running
    assert np.array_equal(item.p, p) and item.V.shape == (642, 3) and item.F.shape == (1280, 3)
    assert item.iteration == 30 and [r["iteration"] for r in item.history] == list(range(1, 31))
    assert item.guidance == "target"
    # snapshots every 10 iterations from the checkpoint, then the final probabilities
    assert [it for it, _ in item.snapshots] == [0, 10, 20, 30]
    assert np.array_equal(item.snapshots[-1][1], p)
    assert not np.allclose(item.snapshots[0][1], p)  # the start of the optimisation looks different


def test_reads_an_edit_output_a_segmentation_and_a_mesh_with_probabilities(work, caplog):
    from hl.viewer.items import MESH, SEGMENTATION, load_item

    edited = load_item(work / "edited.ply")
    assert edited.kind == MESH and np.array_equal(edited.p, np.load(work / "edited.probabilities.npy"))
    assert not np.allclose(edited.V, load_item(work / "blob.obj", work / "top.npy").V)  # the extruded geometry

    seg = load_item(work / "seg")
    labels = np.load(work / "seg" / "labels.npy")
    assert seg.kind == SEGMENTATION and seg.label_names == ["top", "bottom"]
    assert np.array_equal(seg.labels, labels) and seg.p is None
    assert seg.label_colors.shape == (2, 3) and math.isclose(seg.label_share.sum(), 1.0, abs_tol=1e-3)

    with_p = load_item(work / "blob.obj", work / "bottom.npy")
    assert np.allclose(with_p.p, 1 - np.load(work / "top.npy"), atol=1e-6)

    bare = load_item(work / "blob.obj")
    assert bare.p is None
    assert "no region rides with this mesh" in caplog.text and "showing the bare mesh" in caplog.text


@pytest.mark.parametrize("make, message", [
    (lambda d: d / "nothing-here", "no such file or folder"),
    (lambda d: d.joinpath("notes.txt").write_text("hi") and d / "notes.txt", "unsupported mesh format"),
    (lambda d: (d / "empty-folder").mkdir() or d / "empty-folder", "neither a highlight run"),
])
def test_a_path_that_is_neither_a_run_nor_a_mesh_is_one_line_and_exit_2(tmp_path, capsys, make, message):
    path = make(tmp_path)
    assert hl_main(["view", str(path), "--no-browser"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hl: error: ") and message in err[0], err


def test_a_port_in_use_is_one_line_and_exit_2(work, capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert hl_main(["view", str(work / "blob-top"), "--port", str(port), "--no-browser"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"port {port} on 127.0.0.1 is already in use" in err[0], err


@pytest.mark.parametrize("host, message", [("10.255.255.1", "not an address of this machine"),
                                           ("no-such-host.invalid", "not a host name or address")])
def test_a_host_that_is_not_this_machine_is_one_line_and_exit_2(work, capsys, host, message):
    assert hl_main(["view", str(work / "blob-top"), "--host", host, "--port", "8765", "--no-browser"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_probabilities_must_pair_with_mesh_paths(work, capsys):
    assert hl_main(["view", str(work / "blob.obj"), "--probabilities", str(work / "top.npy"),
                    "--probabilities", str(work / "bottom.npy"), "--no-browser"]) == 2
    assert "2 --probabilities file(s) for 1 mesh PATH(s)" in capsys.readouterr().err


def test_hl_help_imports_neither_viser_nor_torch():
    code = ("import sys; from hl.cli import build_parser; build_parser().format_help(); "
            "print([m for m in ('viser', 'torch') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# ----------------------------------------------------------------------------- pieces

def test_picker_returns_the_vertex_under_the_ray():
    from hl.viewer.picking import Picker

    mesh = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    picker = Picker(V, F)
    for v in (0, 17, 101):
        origin = V[v] * 3  # outside the sphere, straight above vertex v
        pick = picker.pick(origin, V[v] - origin)
        assert pick is not None and pick.vertex == v
        assert np.allclose(pick.point, V[v], atol=1e-5) and math.isclose(pick.distance, 2.0, rel_tol=1e-4)
    # a ray slightly off a vertex still names the nearest corner of the face it hits
    target = 0.8 * V[F[5, 0]] + 0.1 * V[F[5, 1]] + 0.1 * V[F[5, 2]]
    assert picker.pick(target * 3, target * -2).vertex == F[5, 0]
    assert picker.pick([3.0, 0, 0], [0, 1.0, 0]) is None  # misses


def test_run_cameras_are_the_view_bank_and_look_at_the_mesh(work):
    import json

    import torch

    from hl.camera import camera_from_view
    from hl.config import config_from_dict
    from hl.normalize import Normalizer
    from hl.raster import Rasterizer
    from hl.anchors import build_anchors
    from hl.viewer.cameras import run_cameras
    from hl.views import ViewBank

    config_dict = json.loads((work / "blob-top" / "config.json").read_text())
    config = config_from_dict(config_dict)
    primary, sampled, exact = run_cameras(config_dict)
    V = hl.load_mesh(work / "blob.obj").V
    unit = Normalizer.fit(V, config.up).to_unit(V)
    F = hl.load_mesh(work / "blob.obj").F
    bank = ViewBank(Rasterizer(unit, F), build_anchors(unit, F, config.optim.field_budget), config.views.primary_view,
                    config.views, config.render, config.optim.seed, torch.device("cpu"))
    assert exact and len(sampled) == len(bank.views) == 16
    assert np.allclose([s.angles for s in sampled], [v.angles for v in bank.views])
    assert np.allclose(primary.angles, config.views.primary_view)
    # viser's OpenCV pose projects points where hl's own camera does
    from viser.transforms import SO3

    for pose in (primary, sampled[3]):
        cam = camera_from_view(*pose.angles, config.render.radius, config.render.fov)
        pixels, _ = cam.project(unit[:50], 100)
        R = SO3(pose.wxyz).as_matrix()
        local = (unit[:50] - pose.position) @ R  # world -> camera (x right, y down, z forward)
        f = 50 / math.tan(pose.fov / 2)
        ours = np.stack([local[:, 0] / local[:, 2] * f + 50, local[:, 1] / local[:, 2] * f + 50], axis=1)
        assert np.allclose(ours, pixels, atol=1e-6)


def test_colour_modes():
    from hl.viewer.colors import srgb_to_linear, vertex_colors

    p = np.array([0.0, 0.3, 0.7, 1.0], np.float32)
    mask = vertex_colors(p, "mask", 0.5)
    assert mask[:2].tolist() == [[180, 180, 180]] * 2 and mask[2:].tolist() == [[204, 255, 0]] * 2
    assert vertex_colors(p, "mask", 0.2)[1].tolist() == [204, 255, 0]
    blend = vertex_colors(p, "blend")
    assert blend[0].tolist() == [180, 180, 180] and blend[3].tolist() == [204, 255, 0]
    assert 180 < blend[1, 1] < blend[2, 1] < 255  # in between, monotone
    cmap = vertex_colors(p, "colormap")
    assert len({tuple(c) for c in cmap}) == 4
    assert srgb_to_linear(np.array([[0, 128, 255]])).tolist() == [[0, 55, 255]]


def test_share_counts_vertices_and_area():
    from hl.highlighted_mesh import highlighted_share

    # two triangles of areas 1/2 and 2 sharing an edge
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -4, 0]], np.float64)
    F = np.array([[0, 1, 2], [0, 3, 1]])
    share_v, share_a = highlighted_share(V, F, np.array([False, False, True, False]))
    assert share_v == 0.25 and math.isclose(share_a, (0.5 / 3) / 2.5)


def test_export_writes_the_thresholded_mask_three_ways(work, tmp_path):
    from hl.highlighted_mesh import load_highlighted
    from hl.viewer.export import export_mask

    item_p = np.load(work / "blob-top" / "probabilities.npy")
    mesh = hl.load_mesh(work / "blob.obj")
    mask = item_p >= 0.3

    npy = export_mask("mask", mesh.V, mesh.F, item_p, 0.3, tmp_path, "blob-top")
    assert npy.name == "blob-top.mask-t0.30.npy"
    assert np.array_equal(hl.load_probabilities(npy, mesh.n_vertices), mask.astype(np.float32))

    ply = export_mask("mesh", mesh.V, mesh.F, item_p, 0.3, tmp_path, "blob-top")
    back = load_highlighted(ply)  # the mask rides as the PLY property and the sidecar
    assert np.array_equal(back.p, mask.astype(np.float32)) and np.array_equal(back.F, mesh.F)
    colors = trimesh.load(ply, process=False).visual.vertex_colors[:, :3]
    assert np.array_equal((colors == [204, 255, 0]).all(1), mask)

    part = export_mask("submesh", mesh.V, mesh.F, item_p, 0.3, tmp_path, "blob-top")
    sub = trimesh.load(part, process=False)
    kept = mesh.F[mask[mesh.F].all(1)]
    assert len(sub.faces) == len(kept) > 0 and len(sub.vertices) == len(np.unique(kept))
    assert np.allclose(np.sort(sub.vertices, axis=0), np.sort(mesh.V[np.unique(kept)], axis=0), atol=1e-6)

    again = export_mask("mask", mesh.V, mesh.F, item_p, 0.3, tmp_path, "blob-top")
    assert again.name == "blob-top.mask-t0.30-2.npy" and npy.exists()  # never over an earlier export
    with pytest.raises(InputError, match="nothing to export"):
        export_mask("submesh", mesh.V, mesh.F, np.zeros_like(item_p), 0.5, tmp_path, "none")


# ----------------------------------------------------------------------------- a run in progress

class _Gate(hl.TargetGuidance):
    """TargetGuidance that holds the optimisation at one iteration until released."""

    def __init__(self, target, hold_at: int):
        super().__init__(target)
        self.calls, self.hold_at = 0, hold_at
        self.reached, self.release = threading.Event(), threading.Event()

    def loss(self, images, views, generator):
        self.calls += 1
        if self.calls == self.hold_at:
            self.reached.set()
            assert self.release.wait(60)
        return super().loss(images, views, generator)


def test_a_run_in_progress_shows_its_checkpoint_and_updates_live(tmp_path):
    from hl.viewer import Viewer
    from hl.viewer.items import load_item
    from hl.viewer.live import Watcher

    mesh_path = _blob(tmp_path)
    run = tmp_path / "live"
    gate = _Gate(_target(mesh_path), hold_at=15)
    worker = threading.Thread(target=hl.highlight, args=(mesh_path,),
                              kwargs=dict(config=_config(30), guidance=gate, run_dir=run, progress=False))
    worker.start()
    try:
        assert gate.reached.wait(60)  # iteration 15 is running; the checkpoint holds iteration 10
        live = load_item(run)
        assert live.running and live.iteration == 10 and live.p is not None
        assert [r["iteration"] for r in live.history] == list(range(1, 11))
        assert not (run / "probabilities.npy").exists()
        viewer = Viewer([live], poll=None, export_dir=tmp_path)
        assert "running, iteration 10 of 30 (updates live)" in viewer._h["run_info"].content
        seen = []

        def replace(index, item):
            seen.append(item)
            viewer._replace_item(index, item)

        watcher = Watcher(lambda: viewer.items, replace)  # polled by hand here
        assert watcher.poll() == 0 and seen == []  # nothing changed yet
    finally:
        gate.release.set()
        worker.join(60)
    assert watcher.poll() == 1 and watcher.poll() == 0
    assert len(seen) == 1 and seen[0].status == "complete" and seen[0].iteration == 30
    assert "complete, iteration 30 of 30" in viewer._h["run_info"].content
    assert f"{100 * (seen[0].p >= 0.5).mean():.1f}% of vertices" in viewer._h["share"].content
    viewer.stop()
    # the field the viewer rebuilt from the checkpoint at iteration 10 is the run's own snapshot at 10
    snapshot_10 = dict(seen[0].snapshots)[10]
    assert np.allclose(live.p, snapshot_10, atol=1e-5)
    assert not np.allclose(live.p, seen[0].p, atol=1e-3)


# ----------------------------------------------------------------------------- the viewer object

@pytest.fixture
def viewer(work, tmp_path):
    from hl.viewer import Viewer, load_item

    v = Viewer([load_item(work / "blob-top"), load_item(work / "seg")], port=None, export_dir=tmp_path, poll=None)
    yield v
    v.stop()


def test_viewer_threshold_scrub_and_export(viewer, tmp_path):
    p = viewer.items[0].p
    viewer.set_threshold(0.9)
    assert f"{100 * (p >= 0.9).mean():.1f}% of vertices" in viewer._h["share"].content
    viewer._h["snap_slider"].value = 0  # what dragging the scrubber does
    assert np.array_equal(viewer.shown_values(0), viewer.items[0].snapshots[0][1])
    assert "iteration 0 of 30" in viewer._h["snap_info"].content
    path = viewer.export("mask")
    assert np.array_equal(np.load(path), (viewer.items[0].snapshots[0][1] >= 0.9).astype(np.float32))
    viewer.set_active(1)
    assert "Parts" in [h.label for h in viewer._item_gui] and viewer.export("mask") is None


def test_viewer_refine_writes_a_new_run_and_leaves_the_source(viewer, work):
    source = work / "blob-top"
    before = _tree_digest(source)
    p = viewer.items[0].p
    below, above = np.where(p < 0.5)[0], np.where(p >= 0.5)[0]
    inside, outside = int(below[np.argmax(p[below])]), int(above[np.argmin(p[above])])  # next to the boundary
    assert viewer.refine(iterations=20) is None and "mark some vertices first" in viewer.refine_status
    viewer.mark(0, inside, "in")
    viewer.mark(0, outside, "out")
    job = viewer.refine(iterations=40)
    job.thread.join(120)
    assert not job.running and "wrote" in viewer.refine_status, viewer.refine_status
    out = Path(job.out_dir)
    assert out.name == "blob-top-refined-1" and out.parent == source.resolve().parent
    refined = viewer.items[-1]
    assert refined.path == out and viewer.active == len(viewer.items) - 1
    assert refined.p[inside] >= 0.5 and refined.p[outside] < 0.5
    assert viewer.clicks[0] == {}
    assert not viewer._h["refine"].disabled and not viewer._h["progress"].visible  # ready for the next round
    assert _tree_digest(source) == before
