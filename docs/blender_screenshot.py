#!/usr/bin/env python
"""The pictures of docs/blender.md: the hl panel in Blender with a highlighted cow, and the region extruded.

Makes a run on the cow that ships with pymeshlab (TargetGuidance fitted to its head, so no CLIP
weights are needed; a real optimisation, the image-space loss in place of CLIP's), writes the add-on
with ``hl blender-addon``, then starts Blender under Xvfb with this same file as its script: it
installs the zip, imports cow.obj with Blender's OBJ importer, loads the run with the add-on's
Open Run (the run was made from the file, so the add-on matches it by vertex positions), and takes
screenshots with ``bpy.ops.screen.screenshot(_area)``: the panel and the highlight in Object Mode
(blender_panel.png); a highlight running in the background, with hl's tiny random CLIP since only its
progress display matters, stopped with Esc afterwards (blender_running.png); Select p >= t and
Blender's own Extrude Along Normals in Edit Mode (blender_extrude.png).

    python docs/blender_screenshot.py [--out docs/images] [--work /tmp/hl-blender-shots]

Needs Blender (``apt install blender``) and Xvfb (``apt install xvfb``).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

try:
    import bpy
except ImportError:
    bpy = None

ROOT = Path(__file__).resolve().parents[1]
SIZE = (1400, 860)


# ---------------------------------------------------------------- in hl's Python
def cow_run(work: Path) -> Path:
    """The viewer pictures' TargetGuidance run on pymeshlab's cow (its head), so both pages show the same region."""
    sys.path.insert(0, str(Path(__file__).parent))
    from viewer_screenshots import cow_run as viewer_cow_run

    return viewer_cow_run(work)


def cow_obj() -> Path:
    import pymeshlab

    return Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "cow.obj"


def main() -> None:
    import argparse
    import shutil
    import subprocess

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(ROOT / "docs" / "images"))
    parser.add_argument("--work", default="/tmp/hl-blender-shots")
    args = parser.parse_args()
    out, work = Path(args.out).resolve(), Path(args.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    for tool in ("blender", "xvfb-run"):
        if shutil.which(tool) is None:
            sys.exit(f"{tool} not found (apt install blender xvfb)")
    run = cow_run(work)
    addon = work / "hl_blender.zip"
    subprocess.run([str(Path(sys.executable).with_name("hl")), "blender-addon", "-o", str(addon)], check=True)
    home = work / "blender-home"
    for sub in ("scripts", "config", "tmp"):
        (home / sub).mkdir(parents=True, exist_ok=True)
    env = dict(__import__("os").environ, BLENDER_USER_SCRIPTS=str(home / "scripts"),
               BLENDER_USER_CONFIG=str(home / "config"), TMPDIR=str(home / "tmp"))
    start = work / "start.blend"  # Blender opening a file shows no splash screen
    subprocess.run(["blender", "-b", "--factory-startup", "--python-expr",
                    f"import bpy; bpy.ops.wm.save_as_mainfile(filepath={str(start)!r})"], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    w, h = SIZE
    subprocess.run(["xvfb-run", "-a", "-s", f"-screen 0 {w}x{h}x24", "blender", "--factory-startup", str(start),
                    "--window-geometry", "0", "0", str(w), str(h), "--enable-event-simulate", "--python-exit-code", "1",
                    "--python", __file__, "--", str(addon), str(cow_obj()), str(run), str(out), str(work / "runs")],
                   check=True, env=env)
    from PIL import Image

    for name in ("blender_panel.png", "blender_running.png", "blender_extrude.png"):
        Image.open(out / name).convert("RGB").save(out / name, optimize=True)  # a third smaller than Blender's
        print("wrote", out / name)


# ---------------------------------------------------------------- inside Blender
def in_blender() -> None:
    addon, mesh, run, out, runs = sys.argv[sys.argv.index("--") + 1:]
    steps = iter(blender_steps(addon, mesh, run, Path(out), runs))

    def tick():
        try:
            return next(steps)
        except StopIteration:
            bpy.ops.wm.quit_blender()
        except Exception:
            import traceback

            traceback.print_exc()
            sys.exit(1)
        return None

    bpy.app.timers.register(tick, first_interval=1.0)


def view3d():
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    return window, area, region


def blender_steps(addon, mesh, run, out: Path, runs):
    """One step per timer tick, so that Blender draws between them; each yields the seconds to wait."""
    from mathutils import Euler

    bpy.context.preferences.view.smooth_view = 0
    bpy.ops.preferences.addon_install(filepath=addon)
    bpy.ops.preferences.addon_enable(module="hl_blender")
    bpy.context.preferences.addons["hl_blender"].preferences.runs_folder = runs
    bpy.data.objects.remove(bpy.data.objects["Cube"])
    bpy.ops.wm.obj_import(filepath=mesh)
    cow = bpy.context.selected_objects[0]
    cow.name = "cow"
    bpy.context.view_layer.objects.active = cow
    bpy.ops.object.shade_smooth()
    window, area, region = view3d()
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.hl.open_run(directory=run)  # the panel's Open Run..., with the folder chosen
    settings = bpy.context.scene.hl
    settings.object, settings.region = "cow", "head"
    # the sidebar opens on its first tab; for the picture, leave only hl's panels in it
    others = [cls for cls in bpy.types.Panel.__subclasses__() if getattr(cls, "bl_space_type", "") == "VIEW_3D"
              and getattr(cls, "bl_region_type", "") == "UI" and getattr(cls, "bl_category", "") != "hl"
              and getattr(cls, "is_registered", False)]
    for cls in sorted(others, key=lambda c: not getattr(c, "bl_parent_id", "")):  # sub-panels first
        bpy.utils.unregister_class(cls)
    yield 1.0
    window, area, region = view3d()
    space = area.spaces.active
    space.show_region_ui = True
    space.overlay.show_floor = space.overlay.show_axis_x = space.overlay.show_axis_y = False
    space.shading.light = "STUDIO"
    # the sidebar shows its first tab (Item, whose Transform panel is Blender's own): Ctrl+Wheel over the
    # tabs (at the sidebar's right edge, away from any number field) goes to the next one, hl; then the
    # pointer leaves, so that no tooltip shows
    ui = next(r for r in area.regions if r.type == "UI")
    x, y = ui.x + ui.width - 8, ui.y + ui.height - 40
    window.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
    window.event_simulate(type="WHEELDOWNMOUSE", value="PRESS", x=x, y=y, ctrl=True)
    yield 0.5
    window.event_simulate(type="MOUSEMOVE", value="NOTHING", x=area.x + 40, y=area.y + 40)
    r3d = space.region_3d
    r3d.view_rotation = Euler((math.radians(75), 0.0, math.radians(70))).to_quaternion()
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.view3d.view_selected()
    r3d.view_distance *= 0.8
    yield 2.0
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.screen.screenshot_area(filepath=str(out / "blender_panel.png"))
    yield 0.5
    # a run in progress (hl's tiny random CLIP: only the progress display is of interest), then Esc
    from hl_blender import operators

    settings.options = "--clip hl-tiny:random --iterations 60 --bank-size 16"
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.hl.highlight("INVOKE_DEFAULT")
    while operators.RUNNING["cow"].done < 4:
        yield 0.5
    yield 1.2  # the status bar and the panel redraw about once a second
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.screen.screenshot(filepath=str(out / "blender_running.png"))
    operators.RUNNING["cow"].cancel()
    while "cow" in operators.RUNNING:
        yield 0.5
    settings.options = ""
    with bpy.context.temp_override(window=window, area=area, region=region, active_object=cow):
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.hl.select(threshold=0.5)
        bpy.ops.mesh.extrude_region_shrink_fatten(TRANSFORM_OT_shrink_fatten={"value": 0.03})
    yield 2.0
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.screen.screenshot_area(filepath=str(out / "blender_extrude.png"))
    yield 0.5


if __name__ == "__main__":
    if bpy is not None:
        in_blender()
    else:
        main()
