"""The add-on's modal operators in Blender with its window (Xvfb): progress, Esc, Resume.

blender_ui_checks.py presses the panel's buttons (operators invoked in the 3D
view) and a simulated Esc, from a timer while Blender's event loop runs; what it
saw is compared here with the run directories hl wrote.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.blender.conftest import run_blender


@pytest.fixture(scope="module")
def ui(addon_zip, tmp_path_factory):
    work = tmp_path_factory.mktemp("blender_ui")
    facts = run_blender("blender_ui_checks.py", work / "facts.json", addon_zip, work / "runs", ui=True,
                        home=work / "home")
    if "crash" in facts:
        pytest.fail(f"the UI checks failed inside Blender:\n{facts['crash']}")
    return facts


def _p(run) -> np.ndarray:
    return np.load(Path(run) / "probabilities.npy").astype(np.float64)


def test_modal_highlight_runs_in_the_background_and_puts_its_result_on_the_object(ui):
    m = ui["modal"]
    assert m["returned"] == ["RUNNING_MODAL"] and m["return_seconds"] < 1.0  # the button returns at once
    done = [d for d, total, _ in m["progress"] if total == 3]
    assert done and done == sorted(done) and done[-1] == 3
    assert any("iteration 1/3" in status or "iteration 2/3" in status for _, _, status in m["progress"])
    assert all("Esc to stop" in status for _, _, status in m["progress"])
    # Blender kept running its event loop (this timer asks for 0.1 s) while hl computed
    gaps = np.diff(m["tick_times"])
    assert m["ticks_while_running"] >= 5 and np.median(gaps) < 0.5
    assert m["groups"] == ["hl:top"] and "hl:highlight" in m["colors"]
    np.testing.assert_array_equal(np.array(m["weights"], np.float64), _p(m["run"]))


def test_esc_stops_the_run_with_a_checkpoint_and_resume_finishes_it(ui):
    c, r = ui["cancel"], ui["resume"]
    assert c["returned"] == ["RUNNING_MODAL"] and "stopping after this iteration" in c["status_while_stopping"]
    record = c["record"]
    assert record["status"] == "interrupted" and c["checkpoint"]
    assert c["escaped_at"] <= record["iterations_done"] < 500
    assert c["groups"] == ["hl:top"] and c["hl_run"] == ui["modal"]["run"]  # nothing applied from a stopped run
    assert r["returned"] == ["RUNNING_MODAL"]
    assert r["record"]["status"] == "complete" and r["record"]["iterations_done"] == r["iterations"]
    assert r["hl_run"] == c["resumable"] and r["resumable"] is None
    assert r["groups"] == ["hl:top", "hl:bottom"]
    np.testing.assert_array_equal(np.array(r["weights"], np.float64), _p(c["resumable"]))
