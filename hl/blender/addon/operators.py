"""The add-on's operators: ``bpy.ops.hl.highlight``, ``segment``, ``refine``, ``stylize``, ``resume``,
``open_run``, ``select``, ``cancel``.

Each command operator exports the object, starts the hl command in the
background and, in the viewport, follows it as a modal operator (progress in
the status bar and the panel; Esc stops it: hl checkpoints, and Resume goes
on). With ``wait=True``, and always in background mode (``blender -b``), it
blocks until the command ends. Unset properties take the panel's values, so
``bpy.ops.hl.highlight(region="hat")`` uses the panel's preset, CLIP, ...;
``options`` passes more hl options as they are (they win over the panel's).
Every failure is one line in a report: in a script, ``bpy.ops`` raises it as
a ``RuntimeError``.
"""

from __future__ import annotations

import atexit
import shlex
import time
from pathlib import Path

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    StringProperty,
)

from . import meshio, results
from .jobs import Job, UserError, find_executable, sibling_executable

#: Object name -> the Job running on it (what the panel shows; one job per object).
RUNNING: dict[str, Job] = {}

PRESETS = [("paper", "Paper", "the paper's settings (2500 iterations)"),
           ("fast", "Fast", "fewer iterations and views, for a first look")]
PRECISIONS = [("auto", "Auto", "bf16/fp16 where the hardware has it, else fp32"),
              ("fp32", "fp32", ""), ("bf16", "bf16", ""), ("fp16", "fp16", "")]


def preferences(context):
    return context.preferences.addons[__package__].preferences


def settings(context):
    return context.scene.hl


def runs_root(context) -> Path:
    """Where runs go: the preference, else ``hl_runs/`` beside the saved .blend, else ``~/hl_runs``."""
    folder = preferences(context).runs_folder.strip()
    if folder:
        return Path(bpy.path.abspath(folder)).expanduser().resolve()
    if bpy.data.filepath:
        return Path(bpy.data.filepath).resolve().parent / "hl_runs"
    return Path.home() / "hl_runs"


def new_run_dir(root: Path, stem: str) -> Path:
    """``ROOT/STEM``, or ``STEM-2``, ``-3``, ...: the first name not taken (a run never overwrites one)."""
    path, k = root / stem, 2
    while path.exists():
        path, k = root / f"{stem}-{k}", k + 1
    return path


def refined_dir(run_dir: Path) -> Path:
    """``RUN-refined-1`` (or -2, ...) beside the run: the name ``hl refine`` picks itself."""
    k = 1
    while run_dir.with_name(f"{run_dir.name}-refined-{k}").exists():
        k += 1
    return run_dir.with_name(f"{run_dir.name}-refined-{k}")


def target_object(context, name: str = ""):
    """The object to work on: ``name``, else the active object; a mesh not busy with another run."""
    obj = bpy.data.objects.get(name) if name else context.active_object
    if name and obj is None:
        raise UserError(f"no object named {name}")
    if obj is None or obj.type != "MESH":
        raise UserError("no mesh selected: make a mesh object active first")
    if obj.name in RUNNING:
        raise UserError(f"hl is already running on {obj.name}: wait for it, or press Esc to stop it")
    return obj


def recorded_run(obj, key: str = "hl_run") -> Path:
    run = obj.get(key)
    if not run:
        raise UserError(f"{obj.name} has no highlight run: Highlight first, or Open run")
    run = Path(run)
    if not run.is_dir():
        raise UserError(f"{obj.name}'s run folder {run} is gone")
    return run


def split_options(text: str) -> list[str]:
    try:
        return shlex.split(text or "")
    except ValueError as exc:
        raise UserError(f"options: {exc} in '{text}'") from None


def redraw(context, viewport: bool = False) -> None:
    """Redraw the sidebars of the 3D views (the panel), and with ``viewport`` the views themselves."""
    screen = getattr(context, "screen", None)
    for area in (screen.areas if screen else ()):
        if area.type == "VIEW_3D":
            if viewport:
                area.tag_redraw()
                continue
            for region in area.regions:
                if region.type == "UI":
                    region.tag_redraw()


class Plan:
    """What a command operator runs, and what it does when the command ends."""

    def __init__(self, argv, label, finish, stopped=None, units=1, result=None):
        self.argv, self.label, self.units = argv, label, units
        self.finish, self.stopped, self.result = finish, stopped, result


def unchanged(obj, digest: str, result: Path) -> None:
    """Refuse to map a result back onto a mesh that was edited while hl ran."""
    if meshio.sha256(results.export_bytes(obj)) != digest:
        raise UserError(f"{obj.name} changed while hl ran, so its vertices may no longer match; the result is in "
                        f"{result}: Open run on a matching mesh")


class _Command:
    """Start an hl command, follow it (modal) or wait for it, then apply its result."""

    wait: BoolProperty(name="Wait", default=False, options={"SKIP_SAVE"},
                       description="Block until hl finishes (for scripts; always so in background mode)")
    options: StringProperty(name="Options", default="", options={"SKIP_SAVE"},
                            description="More hl options, as on the command line "
                                        "(e.g. --clip ViT-B-32:openai --iterations 500); they win over the panel's")
    target: StringProperty(name="Object", default="", options={"SKIP_SAVE"},
                           description="Blender object to work on (default: the active object)")

    def value(self, context, name):
        """The operator's property if it was given, else the panel's."""
        return getattr(self, name) if self.properties.is_property_set(name) else getattr(settings(context), name)

    def extra_options(self, context) -> list[str]:
        return split_options(self.options if self.properties.is_property_set("options") else settings(context).options)

    def optimiser_options(self, context, preset: bool = True) -> list[str]:
        argv = ["--preset", self.value(context, "preset")] if preset else []
        if self.value(context, "iterations") > 0:
            argv += ["--iterations", str(self.value(context, "iterations"))]
        if self.value(context, "clip").strip():
            argv += ["--clip", self.value(context, "clip").strip()]
        if self.value(context, "precision") != "auto":
            argv += ["--precision", self.value(context, "precision")]
        return argv + ["--seed", str(self.value(context, "seed"))]

    def plan(self, context, obj) -> Plan:
        raise NotImplementedError

    def invoke(self, context, event):
        return self.execute(context)

    def execute(self, context):
        try:
            obj = target_object(context, self.target)
            self._plan = self.plan(context, obj)
            log = runs_root(context) / "logs" / f"{self._plan.result.name}-{time.strftime('%Y%m%d-%H%M%S')}.log"
            self._job = Job(self._plan.argv, self._plan.label, self._plan.units, log=log)
        except UserError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._name = obj.name
        if self.wait or bpy.app.background or context.window is None:
            return self._blocking(context)
        RUNNING[obj.name] = self._job
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        self._show(context)
        return {"RUNNING_MODAL"}

    def _blocking(self, context):
        wm, shown, last = context.window_manager, context.window is not None, [-1]

        def update(job):
            if shown:
                wm.progress_update(int(1000 * job.fraction))
            if int(10 * job.fraction) != last[0]:
                last[0] = int(10 * job.fraction)
                print(job.status().replace(" \u2014 Esc to stop", ""), flush=True)

        if shown:
            wm.progress_begin(0, 1000)
        try:
            self._job.wait(update)
        finally:
            if shown:
                wm.progress_end()
        return self._finish(context)

    def _show(self, context) -> None:
        """Status bar and panel, when what they show changed (redrawing costs the UI time)."""
        status = self._job.status()
        if status == getattr(self, "_shown", None):
            return
        self._shown = status
        workspace = getattr(context, "workspace", None)
        if workspace is not None:
            workspace.status_text_set(status)
        redraw(context)

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()
            self._show(context)
            return {"RUNNING_MODAL"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if not job.poll():
            self._show(context)
            return {"PASS_THROUGH"}
        self._end(context)
        return self._finish(context)

    def cancel(self, context):  # Blender ends the operator (a file is loaded, the window closes)
        self._job.cancel()
        self._end(context)

    def _end(self, context) -> None:
        context.window_manager.event_timer_remove(self._timer)
        RUNNING.pop(self._name, None)
        workspace = getattr(context, "workspace", None)
        if workspace is not None:
            workspace.status_text_set(None)
        redraw(context, viewport=True)

    def _finish(self, context):
        job, plan = self._job, self._plan
        obj = bpy.data.objects.get(self._name)
        if job.returncode == 0:
            try:
                if obj is None:
                    raise UserError(f"{self._name} is gone; the result is in {plan.result}")
                message = plan.finish(obj)
            except UserError as exc:
                self.report({"ERROR"}, str(exc))
                return {"CANCELLED"}
            self.report({"INFO"}, message)
            return {"FINISHED"}
        if job.interrupted:
            where = f"after iteration {job.done} of {job.total}" if job.total else "before its first iteration"
            message = f"hl: {job.label} stopped {where}; its checkpoint is in {plan.result}"
            if plan.stopped is not None and obj is not None:
                message += plan.stopped(obj)
            self.report({"WARNING"}, message)
            return {"FINISHED"}
        self.report({"ERROR"}, job.error_message())
        return {"CANCELLED"}


class _Optimiser:
    preset: EnumProperty(name="Preset", items=PRESETS, default="paper", options={"SKIP_SAVE"})
    iterations: IntProperty(name="Iterations", default=0, min=0, options={"SKIP_SAVE"},
                            description="Optimisation steps (0: the preset's)")
    clip: StringProperty(name="CLIP", default="", options={"SKIP_SAVE"},
                         description="CLIP model, ARCH:PRETRAINED (e.g. ViT-B-32:openai); empty: hl's auto")
    precision: EnumProperty(name="Precision", items=PRECISIONS, default="auto", options={"SKIP_SAVE"})
    seed: IntProperty(name="Seed", default=0, min=0, options={"SKIP_SAVE"})
    object: StringProperty(name="Object name", default="", options={"SKIP_SAVE"},
                           description="What the mesh is, for the prompt (default: the Blender object's name)")


def _hl(context) -> str:
    return find_executable(preferences(context).hl_path, "hl")


class HL_OT_highlight(_Command, _Optimiser, bpy.types.Operator):
    """Highlight a region named in text: a vertex group hl:<region> with weights p"""

    bl_idname = "hl.highlight"
    bl_label = "Highlight"
    bl_options = {"REGISTER", "UNDO"}

    region: StringProperty(name="Region", default="", options={"SKIP_SAVE"},
                           description="What to highlight, e.g. shinguards")
    output: StringProperty(name="Run folder", default="", subtype="DIR_PATH", options={"SKIP_SAVE"},
                           description="Run folder (default: a new one in the runs folder)")

    def plan(self, context, obj) -> Plan:
        region = self.value(context, "region").strip()
        if not region:
            raise UserError("empty region prompt: type what to highlight, e.g. shinguards")
        what = self.value(context, "object").strip() or obj.name
        hl = _hl(context)
        extra = self.extra_options(context)
        root = runs_root(context)
        mesh, digest, _ = results.export_mesh(obj, root)
        run = Path(bpy.path.abspath(self.output)).resolve() if self.output else \
            new_run_dir(root, f"{meshio.safe_name(obj.name)}-{meshio.safe_name(region)}")
        argv = [hl, "highlight", str(mesh), "--object", what, "--region", region, "-o", str(run),
                "--progress", "lines", "--up", results.up_axis(obj), *self.optimiser_options(context), *extra]

        def finish(obj):
            unchanged(obj, digest, run)
            name = results.apply_highlight(obj, run, region)
            return f"hl: {name} on {obj.name} ({run})"

        def stopped(obj):
            obj["hl_resumable"] = str(run)
            return "; Resume in the hl panel continues it"

        return Plan(argv, f"highlight '{region}' on {obj.name}", finish, stopped, result=run)


class HL_OT_resume(_Command, bpy.types.Operator):
    """Continue the object's stopped highlight run from its checkpoint"""

    bl_idname = "hl.resume"
    bl_label = "Resume"
    bl_options = {"REGISTER", "UNDO"}

    iterations: IntProperty(name="Iterations", default=0, min=0, options={"SKIP_SAVE"},
                            description="Iterations in all (0: the run's own)")

    def plan(self, context, obj) -> Plan:
        run = recorded_run(obj, "hl_resumable" if obj.get("hl_resumable") else "hl_run")
        hl = _hl(context)
        results.check_belongs(obj, run)
        digest = meshio.sha256(results.export_bytes(obj))
        argv = [hl, "highlight", "--resume", str(run), "--progress", "lines"]
        if self.iterations > 0:
            argv += ["--iterations", str(self.iterations)]
        argv += split_options(self.options)

        def finish(obj):
            unchanged(obj, digest, run)
            name = results.apply_highlight(obj, run)
            return f"hl: {name} on {obj.name} ({run})"

        def stopped(obj):
            obj["hl_resumable"] = str(run)
            return "; Resume continues it"

        return Plan(argv, f"resume {run.name} on {obj.name}", finish, stopped, result=run)


class HL_OT_segment(_Command, _Optimiser, bpy.types.Operator):
    """Segment into named parts (hl-segment): one material slot and one vertex group per part"""

    bl_idname = "hl.segment"
    bl_label = "Segment"
    bl_options = {"REGISTER", "UNDO"}

    regions: StringProperty(name="Parts", default="", options={"SKIP_SAVE"},
                            description="The parts, separated by commas, e.g. head, body, legs")

    def plan(self, context, obj) -> Plan:
        regions = [r.strip() for r in self.value(context, "regions").replace("\n", ",").split(",") if r.strip()]
        if not regions:
            raise UserError("no parts: type the parts, separated by commas, e.g. head, body, legs")
        what = self.value(context, "object").strip() or obj.name
        segment = sibling_executable(_hl(context), "hl-segment")
        extra = self.extra_options(context)
        root = runs_root(context)
        mesh, digest, _ = results.export_mesh(obj, root)
        out = new_run_dir(root, f"{meshio.safe_name(obj.name)}-segmentation")
        argv = [segment, str(mesh), "--object", what, "--regions", *regions, "-o", str(out), "--progress", "lines",
                "--up", results.up_axis(obj), *self.optimiser_options(context), *extra]

        def finish(obj):
            unchanged(obj, digest, out)
            names = results.apply_segmentation(obj, out)
            return f"hl: {len(names)} parts on {obj.name}: {', '.join(names)} ({out})"

        return Plan(argv, f"segment {obj.name} into {', '.join(regions)}", finish, units=len(regions), result=out)


class HL_OT_refine(_Command, bpy.types.Operator):
    """Put the selected vertices in (or take them out of) the region with hl refine; a new run beside the old"""

    bl_idname = "hl.refine"
    bl_label = "Refine"
    bl_options = {"REGISTER", "UNDO"}

    mode: EnumProperty(name="Clicks", default="INCLUDE", options={"SKIP_SAVE"},
                       items=[("INCLUDE", "In", "the selected vertices belong to the region"),
                              ("EXCLUDE", "Out", "the selected vertices do not belong to the region")])
    iterations: IntProperty(name="Iterations", default=0, min=0, options={"SKIP_SAVE"},
                            description="Optimisation steps (0: hl refine's default, 200)")

    def plan(self, context, obj) -> Plan:
        run = recorded_run(obj)
        hl = _hl(context)
        extra = self.extra_options(context)
        results.check_belongs(obj, run)
        ids = results.selected_vertices(obj)
        if not ids:
            raise UserError("no vertices selected: select the vertices to put in (or take out of) the region "
                            "in Edit Mode")
        digest = meshio.sha256(results.export_bytes(obj))
        out = refined_dir(run)
        iterations = self.iterations if self.properties.is_property_set("iterations") \
            else settings(context).refine_iterations
        argv = [hl, "refine", str(run), "--include" if self.mode == "INCLUDE" else "--exclude",
                ",".join(map(str, ids)), "-o", str(out), "--progress", "lines"]
        if iterations > 0:
            argv += ["--iterations", str(iterations)]
        argv += extra
        region = obj.get("hl_region") or results.run_region(run)

        def finish(obj):
            unchanged(obj, digest, out)
            name = results.apply_highlight(obj, out, region)
            return f"hl: {name} on {obj.name} refined by {len(ids)} vertices ({out})"

        what = "in" if self.mode == "INCLUDE" else "out"
        return Plan(argv, f"refine '{region}' on {obj.name} ({len(ids)} vertices {what})", finish, result=out)


class HL_OT_stylize(_Command, _Optimiser, bpy.types.Operator):
    """Stylize by text (hl stylize): colours as the colour attribute hl:style, the displacement as a shape key"""

    bl_idname = "hl.stylize"
    bl_label = "Stylize"
    bl_options = {"REGISTER", "UNDO"}

    prompt: StringProperty(name="Style", default="", options={"SKIP_SAVE"},
                           description="The style, e.g. a wooden chair")
    within: BoolProperty(name="Within the highlight", default=False, options={"SKIP_SAVE"},
                         description="Stylize only the object's highlighted region (its run)")

    def plan(self, context, obj) -> Plan:
        s = settings(context)
        prompt = (self.prompt if self.properties.is_property_set("prompt") else s.style_prompt).strip()
        if not prompt:
            raise UserError("empty style prompt: type a style, e.g. a wooden chair")
        within = self.within if self.properties.is_property_set("within") else s.style_within
        hl = _hl(context)
        extra = self.extra_options(context)
        region_run = recorded_run(obj) if within else None
        if region_run is not None:
            results.check_belongs(obj, region_run)
        root = runs_root(context)
        mesh, digest, _ = results.export_mesh(obj, root)
        run = new_run_dir(root, f"{meshio.safe_name(obj.name)}-style-{meshio.safe_name(prompt)}")
        argv = [hl, "stylize", str(mesh), "--prompt", prompt, "-o", str(run), "--progress", "lines",
                "--up", results.up_axis(obj)]
        if region_run is not None:
            argv += ["--within", str(region_run)]
        argv += [*self.optimiser_options(context, preset=False), *extra]

        def finish(obj):
            unchanged(obj, digest, run)
            key = results.apply_stylize(obj, run, prompt)
            return f"hl: shape key {key} and colours hl:style on {obj.name} ({run})"

        return Plan(argv, f"stylize {obj.name} as '{prompt}'", finish, result=run)


class HL_OT_open_run(bpy.types.Operator):
    """Load an hl run (highlight, refinement, segmentation or stylization) onto the matching active object"""

    bl_idname = "hl.open_run"
    bl_label = "Open Run"
    bl_options = {"REGISTER", "UNDO"}

    directory: StringProperty(name="Run folder", subtype="DIR_PATH")
    target: StringProperty(name="Object", default="", options={"SKIP_SAVE"})
    filter_folder: BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        try:
            obj = target_object(context, self.target)
            if not self.directory:
                raise UserError("no run folder given")
            run = Path(bpy.path.abspath(self.directory)).resolve()
            if not run.is_dir():
                raise UserError(f"{run}: no such folder")
            kind = results.run_kind(run)
            results.check_belongs(obj, run)
            if kind == "segmentation":
                names = results.apply_segmentation(obj, run)
                message = f"hl: {len(names)} parts on {obj.name}: {', '.join(names)}"
            elif kind == "stylize":
                key = results.apply_stylize(obj, run, results.run_region(run, "prompt"))
                message = f"hl: shape key {key} on {obj.name}"
            elif kind == "highlight":
                message = f"hl: {results.apply_highlight(obj, run)} on {obj.name}"
            else:
                obj["hl_resumable"] = str(run)
                message = f"hl: {run.name} has not finished; Resume in the hl panel continues it"
        except UserError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, message)
        return {"FINISHED"}


class HL_OT_select(bpy.types.Operator):
    """Select the vertices whose weight in the object's hl group is at least the threshold"""

    bl_idname = "hl.select"
    bl_label = "Select p \u2265 t"
    bl_options = {"REGISTER", "UNDO"}

    threshold: FloatProperty(name="Threshold", default=0.5, min=0.0, max=1.0, options={"SKIP_SAVE"})
    group: StringProperty(name="Vertex group", default="", options={"SKIP_SAVE"},
                          description="Default: the group of the object's last highlight")
    target: StringProperty(name="Object", default="", options={"SKIP_SAVE"})

    def invoke(self, context, event):
        if not self.properties.is_property_set("threshold"):
            self.threshold = settings(context).threshold
        return self.execute(context)

    def execute(self, context):
        try:
            obj = target_object(context, self.target)
            group = self.group or obj.get("hl_group")
            if not group:
                raise UserError(f"{obj.name} has no hl vertex group: Highlight first, or Open run")
            count = results.select_by_weight(obj, group, self.threshold)
        except UserError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"hl: {count} vertices with {group} \u2265 {self.threshold:g}")
        return {"FINISHED"}


class HL_OT_cancel(bpy.types.Operator):
    """Stop the hl command running on the active object (it checkpoints; Resume goes on)"""

    bl_idname = "hl.cancel"
    bl_label = "Stop"

    target: StringProperty(name="Object", default="", options={"SKIP_SAVE"})

    def execute(self, context):
        obj = bpy.data.objects.get(self.target) if self.target else context.active_object
        job = RUNNING.get(obj.name) if obj is not None else None
        if job is None:
            self.report({"ERROR"}, "hl is not running on the active object")
            return {"CANCELLED"}
        job.cancel()
        return {"FINISHED"}


def stop_all() -> None:
    """Blender is quitting: stop every running command (they checkpoint)."""
    for job in list(RUNNING.values()):
        job.cancel()


atexit.register(stop_all)

CLASSES = (HL_OT_highlight, HL_OT_resume, HL_OT_segment, HL_OT_refine, HL_OT_stylize, HL_OT_open_run,
           HL_OT_select, HL_OT_cancel)
