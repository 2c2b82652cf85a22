"""The add-on in headless Blender (Debian's 3.4 in CI), against hl's own output files.

One Blender process (blender_checks.py) installs the zip that ``hl blender-addon``
wrote, runs the operators as a script would (``wait=True``) with hl's tiny
random CLIP, and reports what it finds on the objects; every expected value
here comes from hl's files (probabilities.npy, highlight.ply, labels.npy,
``hl refine`` run directly), never from the add-on. Skips only where Blender
is not installed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hl.highlighted_mesh import GRAY, HIGHLIGHT
from hl.mesh import load_mesh
from tests.blender.addon_modules import load
from tests.blender.conftest import fact, hl_command, run_blender

meshio = load("meshio")
linear_to_srgb = np.vectorize(meshio.linear_to_srgb)


@pytest.fixture(scope="module")
def facts(addon_zip, tmp_path_factory):
    work = tmp_path_factory.mktemp("blender")
    stylize = hl_command("stylize", "--help").returncode == 0
    found = run_blender("blender_checks.py", work / "facts.json", addon_zip, work / "runs",
                        *(["--stylize"] if stylize else []), home=work / "home")
    found["_stylize"], found["_runs"] = stylize, str(work / "runs")
    return found


def _p(run) -> np.ndarray:
    return np.load(Path(run) / "probabilities.npy")


def _weights(values) -> np.ndarray:
    assert None not in values, "every vertex is in the group"
    return np.array(values, dtype=np.float64)


def test_group_weight_of_vertex_i_is_probability_i(facts):
    h = fact(facts, "highlight")
    run = Path(h["run"])
    p = _p(run)
    assert h["group"] == "hl:lid"
    np.testing.assert_array_equal(_weights(h["weights"]), p.astype(np.float64))  # exact, vertex by vertex
    # the mesh hl worked on is Blender's, vertex for vertex (no seams split, loose vertices kept)
    mesh = load_mesh(run / "highlight.ply")
    np.testing.assert_array_equal(mesh.V, np.array(h["co"]).reshape(-1, 3))
    assert mesh.n_vertices == h["n_vertices"] and len(np.setdiff1d(np.arange(mesh.n_vertices), mesh.F)) == 3
    assert max(h["loop_totals"]) == 24 and 4 in h["loop_totals"]  # n-gon caps and quads went as polygons
    assert h["uv_split_vertices"] >= 12  # UV seams: Blender's exporters would split these vertices
    config = json.loads((run / "config.json").read_text())
    assert (config["up"], config["object"], config["region"]) == ("y", "can", "lid")  # turned Y-up: --up y


def test_colour_attribute_is_the_papers_blend(facts):
    h = fact(facts, "highlight")
    p = _p(h["run"]).astype(np.float64)
    rgba = np.array(h["colors"]).reshape(-1, 4)
    assert h["color_domain"] == "POINT" and h["active_color"] == "hl:highlight"
    np.testing.assert_allclose(linear_to_srgb(rgba[:, :3]), GRAY + p[:, None] * (HIGHLIGHT - GRAY), atol=1e-5)


def test_threshold_selects_p_at_least_t(facts):
    t = fact(facts, "threshold")
    p = _p(fact(facts, "highlight")["run"])
    assert t["operator"] == (p >= np.float32(t["operator_t"])).tolist()
    assert t["slider"] == (p >= np.float32(t["slider_t"])).tolist()
    assert 0 < sum(t["operator"]) < sum(t["slider"]) < len(p)


def test_open_run_loads_onto_a_matching_mesh_and_refuses_others(facts):
    o = fact(facts, "open_run")
    run = fact(facts, "highlight")["run"]
    np.testing.assert_array_equal(_weights(o["twin_weights"]), _p(run).astype(np.float64))
    assert o["twin_run"] == run
    cube, moved = o["mismatches"]["Cube"], o["mismatches"]["Moved"]
    assert "belongs to another mesh: it was made on 75 vertices, Cube has 8" in cube["message"]
    assert "same vertex count as Moved, other geometry" in moved["message"]
    for case in (cube, moved):
        assert case["before"] == case["after"]


def test_refine_by_selection_moves_the_vertices_as_hl_refine_does(facts, tmp_path):
    r = fact(facts, "refine")
    source = Path(fact(facts, "highlight")["run"])
    new = Path(r["run"])
    assert new.parent == source.parent and new.name == f"{source.name}-refined-1"  # a new run beside the old
    w = _weights(r["weights"])
    np.testing.assert_array_equal(w, _p(new).astype(np.float64))
    assert json.loads((new / "run.json").read_text())["clicks"]["include"] == sorted(r["chosen"])
    done = hl_command("refine", source, "--include", ",".join(map(str, r["chosen"])), "--guidance", "none",
                      "--iterations", "5", "-o", tmp_path / "cli", "--no-progress")
    assert done.returncode == 0, done.stderr
    np.testing.assert_allclose(w, _p(tmp_path / "cli"), atol=1e-5)
    chosen = r["chosen"]
    assert w[chosen].mean() > _p(source)[chosen].mean() + 0.05
    assert r["mode_after"] == "EDIT"


def test_segmentation_gives_one_material_and_group_per_part(facts):
    s = fact(facts, "segment")
    out = Path(s["out"])
    labels = np.load(out / "labels.npy")
    record = json.loads((out / "labels.json").read_text())
    names = [record["labels"][str(k)] for k in range(len(record["labels"]))]
    assert names == ["top", "bottom"] and s["materials"] == ["hl:top", "hl:bottom"]
    for color, name in zip(s["material_colors"], names):
        np.testing.assert_allclose(color, meshio.hex_to_linear(record["colors"][name]), atol=1e-6)
    # hl's triangles are the fans of Blender's polygons, in order; a polygon takes its triangles' label
    polygons = s["polygons"]
    mesh = load_mesh(record["mesh"])
    fans = [(q[0], q[k], q[k + 1]) for q in polygons for k in range(1, len(q) - 1)]
    np.testing.assert_array_equal(mesh.F, np.array(fans))
    owner = np.repeat(np.arange(len(polygons)), [len(q) - 2 for q in polygons])
    T = mesh.V[mesh.F]
    area = 0.5 * np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    expected = [int(np.argmax(np.bincount(labels[owner == j], weights=area[owner == j], minlength=2)))
                for j in range(len(polygons))]
    assert s["material_index"] == expected
    unanimous = [j for j in range(len(polygons)) if len(set(labels[owner == j])) == 1]
    assert len(unanimous) > 0.8 * len(polygons)
    assert all(s["material_index"][j] == labels[owner == j][0] for j in unanimous)
    for k, name in enumerate(names):
        members = sorted({v for j, q in enumerate(polygons) if expected[j] == k for v in q})
        assert s["groups"][f"hl:{name}"] == members


EXPECTED_REPORTS = {
    "hl_not_found": "hl not found at /nonexistent/bin/hl; set its path in Edit > Preferences > Add-ons > hl",
    "no_mesh": "no mesh selected",
    "not_a_mesh": "no mesh selected",
    "empty_prompt": "empty region prompt",
    "offline_clip": "hl: error: could not fetch CLIP weights 'ViT-B-32:openai'",  # hl's own line
    "refine_other_mesh": "Can-lid belongs to another mesh: it was made on 75 vertices, Cube has 8",
    "refine_nothing_selected": "no vertices selected",
    "refine_no_run": "Cube has no highlight run",
    "segment_no_parts": "no parts",
    "stylize_empty_prompt": "empty style prompt",
    "bad_options": "options: No closing quotation",
}


@pytest.mark.parametrize("case", sorted(EXPECTED_REPORTS))
def test_bad_input_gives_one_report_line_and_changes_nothing(facts, case):
    c = fact(facts, "bad_inputs")[case]
    message = c["message"]
    assert message is not None, "the operator did not fail"
    assert message.startswith("Error: ") and EXPECTED_REPORTS[case] in message
    assert "\n" not in message.strip() and "Traceback" not in message
    assert c["before"] == c["after"]


def test_offline_clip_leaves_no_run_folder(facts):
    fact(facts, "bad_inputs")
    runs = sorted(p.name for p in Path(facts["_runs"]).iterdir())
    assert "Can-lid-2" not in runs


def test_stylize_gives_colours_and_a_shape_key(facts):
    if not facts["_stylize"]:
        pytest.skip("`hl stylize --help` fails: hl stylize is not a subcommand of this hl yet")
    s = fact(facts, "stylize")
    run = Path(s["run"])
    assert s["keys"] == ["Basis", "hl:wooden"] and s["value"] == 1.0
    assert s["basis_after"] == s["basis_before"]
    styled = load_mesh(run / "styled.ply").V
    np.testing.assert_array_equal(np.array(s["key_co"], np.float32).reshape(-1, 3), styled.astype(np.float32))
    colors = np.load(run / "colors.npy").astype(np.float64)
    rgba = np.array(s["colors"]).reshape(-1, 4)
    np.testing.assert_allclose(linear_to_srgb(rgba[:, :3]), np.clip(colors, 0, 1), atol=1e-5)
