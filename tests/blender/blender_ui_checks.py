"""Runs INSIDE Blender with its window (under Xvfb, ``--enable-event-simulate``): the modal operators.

    xvfb-run blender --factory-startup --enable-event-simulate --python blender_ui_checks.py -- FACTS.json ZIP RUNS

Steps, driven by a timer while Blender's event loop runs:
1. ``hl.highlight`` invoked as the panel's button does; it must return at once (modal),
   report progress while Blender keeps handling its timers, and leave group, colours and run;
2. a longer highlight, stopped with a simulated Esc after a few iterations;
3. ``hl.resume`` of the stopped run, which must finish it.
The facts go to FACTS.json for test_blender_ui.py.
"""

import json
import sys
import time
import traceback
from pathlib import Path

import bpy

ARGS = sys.argv[sys.argv.index("--") + 1:]
FACTS, ZIP, RUNS = ARGS[:3]
TINY = "--clip hl-tiny:random --bank-size 8 --primary-view 0,0 --device cpu"
TIMEOUT = 600
facts = {"ticks": []}
state = {"step": "start", "t0": time.monotonic()}


def view3d():
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    return window, area, region


def invoke(operator, **properties):
    """Call an operator as a button in the viewport does (INVOKE_DEFAULT, with a window)."""
    window, area, region = view3d()
    with bpy.context.temp_override(window=window, area=area, region=region):
        return operator("INVOKE_DEFAULT", **properties)


def running():
    import hl_blender.operators as ops

    return ops.RUNNING.get("Ball")


def weights(obj, name):
    index = obj.vertex_groups[name].index
    return [next((g.weight for g in v.groups if g.group == index), None) for v in obj.data.vertices]


def finish():
    with open(FACTS, "w") as f:
        json.dump(facts, f)
    bpy.ops.wm.quit_blender()


def tick():
    try:
        return step()
    except Exception:
        facts["crash"] = traceback.format_exc()
        finish()
        return None


def step():
    now = time.monotonic()
    facts["ticks"].append(now)
    if now - state["t0"] > TIMEOUT:
        facts["crash"] = f"timed out in step {state['step']}"
        finish()
        return None
    ball = bpy.data.objects.get("Ball")
    s = state["step"]
    job = running() if s != "start" else None
    if s == "start":
        bpy.ops.preferences.addon_install(filepath=ZIP)
        bpy.ops.preferences.addon_enable(module="hl_blender")
        bpy.context.preferences.addons["hl_blender"].preferences.runs_folder = RUNS
        bpy.data.objects.remove(bpy.data.objects["Cube"])
        bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2)
        bpy.context.active_object.name = "Ball"
        started = time.monotonic()
        result = invoke(bpy.ops.hl.highlight, region="top", object="ball", options=TINY + " --iterations 3")
        facts["modal"] = {"returned": sorted(result), "return_seconds": time.monotonic() - started,
                          "progress": [], "ticks_while_running": 0}
        state["step"] = "modal"
    elif s == "modal":
        if job is not None:
            facts["modal"]["progress"].append([job.done, job.total, job.status()])
            facts["modal"]["ticks_while_running"] += 1
            facts["modal"].setdefault("tick_times", []).append(now)
        elif "hl_run" not in ball:
            if facts["modal"]["ticks_while_running"]:  # the job ended without a result: see Blender's output
                raise RuntimeError("the modal highlight ended without putting a result on the object")
        else:
            run = ball["hl_run"]
            facts["modal"].update(run=run, groups=[g.name for g in ball.vertex_groups],
                                  weights=weights(ball, "hl:top"),
                                  colors=[a.name for a in ball.data.color_attributes])
            result = invoke(bpy.ops.hl.highlight, region="bottom", object="ball",
                            options=TINY + " --iterations 500 --checkpoint-every 1")
            facts["cancel"] = {"returned": sorted(result), "escaped_at": None}
            state["step"] = "cancel"
    elif s == "cancel":
        window = bpy.context.window_manager.windows[0]
        if job is not None and job.done >= 2 and facts["cancel"]["escaped_at"] is None:
            facts["cancel"]["escaped_at"] = job.done
            window.event_simulate(type="ESC", value="PRESS")
            window.event_simulate(type="ESC", value="RELEASE")
        elif job is not None and facts["cancel"]["escaped_at"] is not None:
            facts["cancel"]["status_while_stopping"] = job.status()
            if job.cancels and "cancelled_at" not in facts["cancel"]:
                facts["cancel"]["cancelled_at"] = job.done  # when the modal operator got the Esc
        elif job is None and facts["cancel"]["escaped_at"] is not None:
            run = Path(ball.get("hl_resumable", ""))
            record = json.loads((run / "run.json").read_text()) if (run / "run.json").is_file() else {}
            facts["cancel"].update(resumable=str(run), record=record, checkpoint=(run / "checkpoint.safetensors").is_file(),
                                   groups=[g.name for g in ball.vertex_groups], hl_run=ball.get("hl_run"))
            total = record.get("iterations_done", 0) + 2
            result = invoke(bpy.ops.hl.resume, iterations=total)
            facts["resume"] = {"returned": sorted(result), "iterations": total}
            state["step"] = "resume"
    elif s == "resume":
        if job is None:
            run = Path(facts["cancel"]["resumable"])
            facts["resume"].update(record=json.loads((run / "run.json").read_text()), hl_run=ball.get("hl_run"),
                                   groups=[g.name for g in ball.vertex_groups],
                                   weights=weights(ball, "hl:bottom") if "hl:bottom" in ball.vertex_groups else None,
                                   resumable=ball.get("hl_resumable"))
            finish()
            return None
    return 0.1


bpy.app.timers.register(tick, first_interval=0.5)
