"""hl.refine / hl refine: clicks are obeyed, the source run is untouched, the new run is an ordinary run."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

import hl
import hl.field
from hl.cli import main as hl_main
from hl.guidance import TargetGuidance
from hl.refine.neighbourhood import SPREAD, click_targets
from hl.refine.refiner import RefineConfig
from hl.refine.session import clear_sessions
from hl.refine.surface import surface_graph
from tests.conftest import torch_threads_kept

TINY = ["--clip", "hl-tiny:random", "--no-progress", "--device", "cpu", "--bank-size", "16"]


def tree(folder: Path) -> dict:
    """Every path under ``folder`` with its bytes (files) or None (folders)."""
    return {p.relative_to(folder).as_posix(): (p.read_bytes() if p.is_file() else None)
            for p in sorted(folder.rglob("*"))}


@pytest.fixture(scope="module")
def capsule():
    """A z-up capsule (578 vertices) and a target region: its top cap."""
    m = trimesh.creation.capsule(height=1.2, radius=0.4, count=[24, 24])
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    return V, F, (V[:, 2] > 0.35).astype(np.float32)


@pytest.fixture(scope="module")
def target_run(capsule, tmp_path_factory):
    """A run directory fitted with TargetGuidance to the top cap (small and fast)."""
    V, F, target = capsule
    config = hl.preset("paper", object="capsule", region="top")
    config.up = "z"
    config.optim.iterations = 150
    config.optim.lr = 2e-3
    config.views.bank_size = 16
    config.views.primary_view = (0.0, 0.0)
    config.render.resolution = 64
    run_dir = tmp_path_factory.mktemp("runs") / "capsule-top"
    result = hl.highlight((V, F), config=config, guidance=TargetGuidance(target), run_dir=run_dir, progress=False)
    assert result.mask.sum() == (target > 0.5).sum()  # the start is right; the clicks below make it wrong
    return run_dir


def clicks_for(V):
    """Two "in" clicks on the side (outside the cap) and two "out" clicks on the cap."""
    side = np.argsort(np.abs(V[:, 2]) + np.abs(V[:, 0] - 0.4))[:2]
    cap = np.argsort(-V[:, 2] + np.abs(V[:, 0]))[:2]
    return [int(i) for i in side], [int(i) for i in cap]


def obeyed(p, include, exclude):
    return bool(np.all(p[include] >= 0.5) and np.all(p[exclude] < 0.5))


def test_refine_obeys_clicks_writes_a_new_run_and_leaves_the_source_untouched(capsule, target_run, tmp_path):
    V, F, target = capsule
    include, exclude = clicks_for(V)
    before = tree(target_run)
    calls = []
    out = tmp_path / "refined"
    result = hl.refine(target_run, include, exclude, guidance=TargetGuidance(target), run_dir=out, progress=False,
                       callback=lambda done, total: calls.append((done, total)))
    assert obeyed(result.probabilities, include, exclude)
    assert tree(target_run) == before  # byte for byte
    total = result.iterations_done  # click-only (more while a click is disobeyed), then guided
    assert total >= RefineConfig().click_iterations + RefineConfig().iterations
    assert calls[0][0] == 1 and calls[-1] == (total, total) and len(calls) == total
    # an ordinary run directory: what hl-edit --run, hl-segment --runs and hl view read
    hm = hl.load_run(out)
    np.testing.assert_array_equal(hm.p, result.probabilities)
    np.testing.assert_array_equal(hm.field.query(V), result.probabilities)  # what the saved field gives, exactly
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "complete" and record["iterations_done"] == total
    assert record["refined_from"]["run"] == str(target_run.resolve())
    assert record["clicks"]["include"] == sorted(include) and record["clicks"]["exclude"] == sorted(exclude)
    assert json.loads((out / "field.json").read_text())["meta"]["clicks"]["include"] == sorted(include)
    for name in ("renders/final.png", "renders/progress.png", "loss.png", "log.csv", "highlight.ply"):
        assert (out / name).is_file()


def test_a_refinement_evaluates_the_whole_field_once(capsule, target_run, monkeypatch):
    """The guard's last word and the result's probabilities share one evaluation (the cost on a big mesh)."""
    V, F, _ = capsule
    include, exclude = clicks_for(V)
    real = hl.field.class_scores
    sizes = []

    def counted(mlp, points, batch_size=65536):
        sizes.append(len(points))
        return real(mlp, points, batch_size)

    monkeypatch.setattr(hl.field, "class_scores", counted)
    result = hl.refine(target_run, include, exclude, guidance="none", progress=False)
    assert sizes.count(len(V)) == 1
    np.testing.assert_array_equal(result.field.query(V), result.probabilities)


def test_the_hold_term_keeps_the_field_where_it_was_away_from_the_clicks(capsule, target_run):
    V, F, _ = capsule
    include, exclude = clicks_for(V)
    source = hl.load_run(target_run)
    far = click_targets(surface_graph(V, F), np.array(include), np.array(exclude), source.p >= 0.5,
                        RefineConfig().reach).hold == 1
    held = hl.refine(target_run, include, exclude, guidance="none", progress=False)
    loose = hl.refine(target_run, include, exclude, guidance="none", progress=False, hold=0.0)
    assert obeyed(held.probabilities, include, exclude)
    assert (held.mask[far] == source.mask[far]).mean() >= 0.98

    def worst(result):  # the most vertices beyond the clicks' reach that any checked field flipped
        return max(c["collateral"] for c in result.field.meta["clicks"]["guard"]["checks"])

    # without it the optimiser obeys the clicks by moving the whole field (the guard then keeps an earlier one)
    assert worst(held) <= 0.02 * far.sum() and worst(loose) > 0.1 * far.sum()


def test_where_the_guard_keeps_the_source_network_the_moves_within_the_reach_stay_on_the_surface(capsule, target_run):
    """An optimisation that swings the whole field: the source network is kept, and what it moved within the
    clicks' reach is kept as surface offsets, onto the clicks' sides; nothing beyond the reach changes."""
    V, F, _ = capsule
    include, exclude = clicks_for(V)
    source = hl.load_run(target_run)
    targets = click_targets(surface_graph(V, F), np.array(include), np.array(exclude), source.p >= 0.5,
                            RefineConfig().reach)
    far = targets.hold == 1
    swung = hl.refine(target_run, include, exclude, guidance="none", progress=False, hold=0.0, click_lr=0.05,
                      click_iterations=10)
    record = swung.field.meta["clicks"]
    assert record["guard"]["kept_iteration"] == 0 and record["guard"]["moves_kept_on_the_surface"] > 0
    np.testing.assert_array_equal(swung.mask[far], source.mask[far])
    changed = np.flatnonzero(swung.mask != source.mask)
    assert len(changed) >= record["guard"]["moves_kept_on_the_surface"]
    side = dict(zip(targets.vertices.tolist(), targets.targets > 0.5))
    assert all(swung.mask[v] == side[v] for v in changed)


def test_refining_a_refined_result_keeps_the_earlier_clicks(capsule, target_run):
    V, _, _ = capsule
    include, exclude = clicks_for(V)
    first = hl.refine(target_run, include[:1], exclude[:1], guidance="none", progress=False)
    # points snap to vertices; a new click replaces an earlier opposite one on the same vertex
    second = hl.refine(first, include_points=V[include[1:]] * 1.0001, exclude_points=V[exclude[1:]],
                       guidance="none", progress=False)
    clicks = second.field.meta["clicks"]
    assert clicks["include"] == sorted(include) and clicks["exclude"] == sorted(exclude)
    assert obeyed(second.probabilities, include, exclude)
    assert second.field.meta["refined_from"]["run"] is None  # came from a Highlight in memory
    flipped = hl.refine(second, include=exclude[:1], guidance="none", progress=False, keep_clicks=True)
    assert exclude[0] in flipped.field.meta["clicks"]["include"]
    assert exclude[0] not in flipped.field.meta["clicks"]["exclude"]


def test_a_refinement_records_the_fit_its_clicks_started_from(capsule, target_run, tmp_path):
    """The first refinement's source prediction, saved with the field and carried by later refinements."""
    V, _, _ = capsule
    include, exclude = clicks_for(V)
    start = hl.load_run(target_run).p >= 0.5
    first = hl.refine(target_run, include[:1], exclude[:1], guidance="none", progress=False, run_dir=tmp_path / "r1")
    assert not np.array_equal(first.mask, start)  # the clicks changed the prediction
    assert np.array_equal(first.field.click_start, start)
    assert np.array_equal(hl.load_run(tmp_path / "r1").field.click_start, start)  # saved with the run
    second = hl.refine(tmp_path / "r1", include[1:], exclude[1:], guidance="none", progress=False)
    assert np.array_equal(second.field.click_start, start)  # the fit the clicks started from, not the last one
    afresh = hl.refine(tmp_path / "r1", include[1:], guidance="none", progress=False, keep_clicks=False)
    assert np.array_equal(afresh.field.click_start, first.mask)  # earlier clicks dropped: a new start
    spreads = second.field.meta["clicks"]["spreads"]
    assert len(spreads) == 4 and all(isinstance(s["swapped"], bool) for s in spreads)


def test_hl_refine_cli_with_the_tiny_random_clip(tmp_path, capsys):
    mesh = tmp_path / "ball.obj"
    trimesh.creation.icosphere(subdivisions=3).export(mesh)
    source = tmp_path / "ball-top"
    assert hl_main(["highlight", str(mesh), "--object", "ball", "--region", "top", "--iterations", "2",
                    "-o", str(source), *TINY]) == 0
    p = np.load(source / "probabilities.npy")
    include, exclude = np.argsort(p)[:2].tolist(), np.argsort(p)[-2:].tolist()  # the most wrong possible
    before = tree(source)
    capsys.readouterr()
    code = hl_main(["refine", str(source), "--include", ",".join(map(str, include)), "--exclude",
                    str(exclude[0]), "--exclude", str(exclude[1]), "--iterations", "3", "--no-progress"])
    out = tmp_path / "ball-top-refined-1"
    assert code == 0, capsys.readouterr().err
    assert "4 of 4 clicks obeyed" in capsys.readouterr().out
    assert tree(source) == before
    refined = hl.load_run(out)
    assert obeyed(refined.p, include, exclude)
    config = json.loads((out / "config.json").read_text())
    # the config records the iterations run: the click-only ones (more than the default while a click was
    # disobeyed) and the 3 guided ones
    click_only = refined.field.meta["clicks"]["click_iterations"]
    assert click_only >= RefineConfig().click_iterations and len((out / "log.csv").read_text().splitlines()) - 1 == click_only + 3
    assert config["clip"] == "hl-tiny:random" and config["optim"]["iterations"] == click_only + 3
    assert refined.field.meta["guidance"] == "clip"  # refined with the run's own CLIP guidance
    recorded = json.loads((out / "run.json").read_text())["clicks"]
    assert recorded["guided_iterations"] == 3 and recorded["click_iterations"] == click_only
    assert recorded["guard"] == refined.field.meta["clicks"]["guard"]
    # the next refinement's default name does not overwrite this one
    assert hl.refine.refined_run_dir(source).name == "ball-top-refined-2"


def test_hl_refine_warns_about_its_meshs_notes_once(tmp_path, capsys):
    """The run's highlight.ply and its input file are the same geometry: one warning, not one per file."""
    ball = trimesh.creation.icosphere(subdivisions=2)
    V = np.concatenate([ball.vertices, ball.vertices[:1]])  # vertex 0 twice
    mesh = tmp_path / "ball.obj"
    trimesh.Trimesh(V, ball.faces, process=False).export(mesh)
    source = tmp_path / "ball-top"
    assert hl_main(["highlight", str(mesh), "--object", "ball", "--region", "top", "--iterations", "1",
                    "-o", str(source), *TINY]) == 0
    capsys.readouterr()
    assert hl_main(["refine", str(source), "--include", "5", "--click-iterations", "5", "--no-progress",
                    "-o", str(tmp_path / "refined")]) == 0
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if "duplicate vert" in line]
    assert len(warnings) == 1, warnings
    summary = re.search(r"refine: 1 click reaches (\d+) (vertex|vertices);", err)  # one click, in English
    assert summary and (summary[2] == "vertex") == (summary[1] == "1"), err


def test_cli_on_a_target_guidance_run_says_it_refines_with_the_clicks_alone(capsule, target_run, tmp_path, capsys):
    V, _, _ = capsule
    include, exclude = clicks_for(V)
    capsys.readouterr()
    code = hl_main(["refine", str(target_run), "--include", ",".join(map(str, include)),
                    "--exclude", ",".join(map(str, exclude)), "-o", str(tmp_path / "r"), "--no-progress",
                    "--iterations", "2"])
    err = capsys.readouterr().err
    assert code == 0
    assert "fitted with target guidance, which cannot be rebuilt" in err and "clicks and the hold term alone" in err
    assert obeyed(hl.load_run(tmp_path / "r").p, include, exclude)
    # a refinement continues with hl refine and its recorded clicks, never with hl highlight --resume
    assert hl_main(["refine", str(tmp_path / "r"), "--click-iterations", "5", "-o", str(tmp_path / "r2"),
                    "--no-progress"]) == 0
    assert "cannot be rebuilt" not in capsys.readouterr().err  # no guided iterations: nothing to warn about
    record = json.loads((tmp_path / "r2" / "run.json").read_text())
    assert record["clicks"]["include"] == sorted(include) and record["clicks"]["exclude"] == sorted(exclude)
    capsys.readouterr()
    assert hl_main(["highlight", "--resume", str(tmp_path / "r")]) == 2
    assert "a refinement by clicks; continue it with: hl refine" in capsys.readouterr().err


def test_hl_refine_stays_callable_after_its_submodules_are_imported(target_run):
    import hl.refine.cli  # noqa: F401  (binds the package to the name hl.refine)

    assert callable(hl.refine)
    with pytest.raises(hl.InputError, match="nothing to refine"):
        hl.refine(target_run, include=[])


def test_a_refinement_of_clicks_alone_does_not_load_torchs_compiler(capsule, target_run, tmp_path):
    """torch.optim and torch.use_deterministic_algorithms import torch._dynamo (about 2 s of start-up);
    click-only iterations need neither. Guided iterations with rendering still get both."""
    import subprocess
    import sys

    V, _, _ = capsule
    include, exclude = clicks_for(V)
    script = ("import sys, hl\n"
              "hl.refine(sys.argv[1], include=[int(sys.argv[2])], exclude=[int(sys.argv[3])], progress=False)\n"
              "print('torch._dynamo' in sys.modules, 'torch._inductor' in sys.modules)\n")
    done = subprocess.run([sys.executable, "-c", script, str(target_run), str(include[0]), str(exclude[0])],
                          capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["False", "False"]


@pytest.fixture(scope="module")
def grown_run(capsule, tmp_path_factory):
    """A run fitted (TargetGuidance) to a WRONG region: the top of the cap (z > 0.78) grown down to z > 0.63.

    (The capsule's cylinder has no vertices between its two end rings at z = +-0.6, so the band
    lies on the hemisphere: three rings of 24 vertices. A fit of 150 steps stops short of them, by how
    much depending on the CPU and the thread count (on a Zen 4 it kept only 28% of the top itself);
    400 steps reach the target exactly with 1 or 2 threads. It pins 1 thread all the same, since the
    count is process-wide and earlier tests leave it at either.)
    """
    V, F, _ = capsule
    config = hl.preset("paper", object="capsule", region="top")
    config.up = "z"
    config.optim.iterations, config.optim.lr = 400, 2e-3
    config.views.bank_size, config.views.primary_view, config.render.resolution = 16, (0.0, 0.0), 64
    config.threads = 1  # (the refinements of this run inherit it)
    run_dir = tmp_path_factory.mktemp("runs") / "capsule-grown"
    with torch_threads_kept():
        hl.highlight((V, F), config=config, guidance=TargetGuidance(V[:, 2] > 0.63), run_dir=run_dir, progress=False)
    return run_dir


def test_a_click_just_outside_the_true_edge_is_obeyed_and_keeps_the_part(capsule, grown_run):
    V, F, _ = capsule
    truth, start = V[:, 2] > 0.78, hl.load_run(grown_run).mask
    assert np.all(start[truth]) and (start & ~truth).sum() >= 20  # the whole top and a band below it (3 rings of 24)
    spill = np.flatnonzero(start & ~truth)
    click = int(spill[np.argmax(V[spill, 2])])  # the wrong vertex nearest the true edge (z = 0.78)
    result = hl.refine(grown_run, exclude=[click], guidance="none", progress=False, reach=0.5)
    mask = result.mask
    assert not mask[click]
    assert mask[truth].mean() >= 0.98  # the part the click's depth says is right stays highlighted

    def iou(m):
        return (m & truth).sum() / (m | truth).sum()

    assert iou(mask) > iou(start)  # the spill beyond the click goes too (three rings: 0.73 -> 0.82)
    spread = result.field.meta["clicks"]["spreads"][0]
    assert spread["wrong"] and spread["vertices"] > 1  # the click spread beyond its own vertex ...
    # ... as far along as its depth allows, not the reach asked for (the band's depth is 3 rings, ~7%)
    assert spread["reach"] == pytest.approx(SPREAD * spread["depth"]) and spread["reach"] < 0.5


def test_successive_refinements_of_a_mesh_reuse_what_a_click_does_not_change(capsule, target_run):
    V, F, target = capsule
    include, exclude = clicks_for(V)
    clear_sessions()
    options = dict(guidance=TargetGuidance(target), progress=False, iterations=2, click_iterations=10)
    fresh = hl.refine(target_run, include[:1], **options)
    from hl.refine import session as sessions

    kept = sessions._kept
    assert kept is not None and kept.highlighter.bank.rasterised <= 2 * kept.highlighter.config.views.n_views
    again = hl.refine(target_run, include[:1], **options)
    assert sessions._kept is kept  # the same rasteriser, anchors, views and surface graph
    np.testing.assert_array_equal(again.probabilities, fresh.probabilities)  # and the same result, bit for bit
    hl.refine(fresh, include[1:], exclude, **options)  # another source, the same mesh and settings
    assert sessions._kept is kept
    hl.refine(target_run, include[:1], **{**options, "seed": 5})  # other views: prepared anew
    assert sessions._kept is not kept


def test_the_help_states_refine_configs_defaults():
    from hl.refine.cli import DEFAULTS

    assert DEFAULTS == {name: getattr(RefineConfig(), name) for name in DEFAULTS}


def test_two_opposite_clicks_the_field_cannot_separate_both_hold_and_change_no_more_than_they_fix(capsule, target_run):
    """Adjacent "in" and "out" clicks on the cap: both hold, and nothing swings beyond their reach.

    The network is smooth in space, so it cannot put two neighbouring vertices on opposite sides;
    pushing on would flip much beyond the clicks. The guard keeps the network whose flips beyond every
    click's reach exceed least what it moves where the clicks reach (the source's included), and the
    surface correction puts the two clicked vertices on their sides.
    """
    V, F, target = capsule
    source = hl.load_run(target_run)
    top = int(np.argmax(V[:, 2]))  # the pole, inside the cap
    neighbour = int(next(v for v in np.unique(F[np.any(F == top, axis=1)]) if v != top))
    result = hl.refine(target_run, include=[top], exclude=[neighbour], guidance="none", progress=False, hold=0.0)
    assert result.mask[top] and not result.mask[neighbour]
    assert result.field.correction is not None and result.field.meta["clicks"]["corrected_vertices"] >= 1
    record = result.field.meta["clicks"]
    targets = click_targets(surface_graph(V, F), np.array([top]), np.array([neighbour]), source.mask, record["reach"])
    far = targets.hold == 1
    flipped_far = int(((result.mask != source.mask) & far).sum())
    checks = record["guard"]["checks"]
    kept = [c for c in checks if c["iteration"] == record["guard"]["kept_iteration"]][0]
    assert kept["score"] == min(c["score"] for c in checks) and kept["collateral"] == flipped_far
    assert flipped_far <= kept["gain"]  # never more flipped beyond the clicks than moved where they reach

def test_the_correction_is_saved_with_the_run_kept_by_a_later_refinement_and_queried_off_the_vertices(
        capsule, target_run, tmp_path):
    V, F, _ = capsule
    top = int(np.argmax(V[:, 2]))
    neighbour = int(next(v for v in np.unique(F[np.any(F == top, axis=1)]) if v != top))
    hl.refine(target_run, include=[top], exclude=[neighbour], guidance="none", progress=False, run_dir=tmp_path / "r1")
    loaded = hl.load_run(tmp_path / "r1")
    correction = loaded.field.correction
    assert correction is not None
    np.testing.assert_allclose(loaded.field.query(V), loaded.p, atol=1e-6)  # probabilities.npy is the field's
    # the most corrected vertex: the network alone puts it on the other side ...
    normalizer = loaded.field.normalizer
    offsets = correction.query(normalizer.to_unit(V))
    v = int(np.argmax(np.abs(offsets)))
    inside = offsets[v] > 0
    network_alone = hl.HighlightField(loaded.field.mlp, normalizer)
    assert (network_alone.query(V[v][None])[0] >= 0.5) != inside and loaded.mask[v] == inside
    # ... and another meshing's vertex next to it (a third of the tolerance off the surface) gets the same offset
    normal = trimesh.Trimesh(V, F, process=False).vertex_normals[v]
    near = V[v] + 0.3 * correction.tolerance / normalizer.scale * normal
    assert correction.query(normalizer.to_unit(near[None]))[0] == pytest.approx(offsets[v], rel=1e-4)
    assert (loaded.field.query(near[None])[0] >= 0.5) == inside
    # a later refinement elsewhere keeps what the earlier one corrected
    side = clicks_for(V)[0][:1]
    again = hl.refine(tmp_path / "r1", include=side, guidance="none", progress=False)
    assert again.mask[top] and not again.mask[neighbour] and again.mask[side].all()
