"""The viewer: a viser page with the items' scene and a control panel.

:class:`Viewer` holds what is on screen (the items, which one the panel is about, the colour mode
and threshold, the clicked vertices, the snapshot shown) and keeps the scene and the panel in step
with it. Every callback of the page goes through one lock, so the page, the live-reload thread and a
running refinement never interleave half-made updates.

The panel, top to bottom: which item and how several are laid out; the highlight (colour mode,
threshold, share highlighted, the vertex last clicked); then for the item in focus its run (prompt,
status, loss curve, config), snapshots, cameras, parts (segmentations), refinement by clicks and
export.
"""

from __future__ import annotations

import json
import logging
import threading
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..highlighted_mesh import highlighted_share
from .colors import MODE_LABELS
from .export import export_mask, mask_of
from .items import RUN, SEGMENTATION, STYLE, Item, load_item
from .live import Watcher
from .refine_job import RefineJob
from .scene import SPACING, ItemScene
from .server import start_server, stop_server

log = logging.getLogger("hl")

LAYOUTS = ("side by side", "one at a time")
CLICK_MODES = ("look", "mark in", "mark out")
#: Guided iterations of a refinement (after its click-only ones): hl.refine's default.
DEFAULT_REFINE_ITERATIONS = 0


class Viewer:
    """Serve ``items`` on a viser page.

    Parameters
    ----------
    items : list of Item
    host : str
        Address to listen on (127.0.0.1: this machine only).
    port : int or None
        Exactly this port, or None for the first free one from 8080.
    export_dir : path
        Where the export buttons write (also sent to the browser as downloads).
    poll : float or None
        Seconds between checks of runs in progress (None: no live reload).
    """

    def __init__(self, items: list[Item], host: str = "127.0.0.1", port: int | None = None,
                 export_dir: str | Path = ".", poll: float | None = 1.0):
        if not items:
            raise InputError("nothing to show")
        self._lock = threading.RLock()
        self._generation = 0
        self.export_dir = Path(export_dir)
        self.server = start_server(host, port)
        self.host = host
        self.items: list[Item] = []
        self.scenes: list[ItemScene] = []
        self.clicks: list[dict[int, str]] = []
        self.scrub: list[int | None] = []
        self.parts_visible: list[list[bool]] = []
        self.active = 0
        self.layout = LAYOUTS[0]
        self.mode = "mask"
        first_run = next((i for i in items if i.config is not None), None)
        self.threshold = float(first_run.config.get("threshold", 0.5)) if first_run else 0.5
        self.click_mode = CLICK_MODES[0]
        self.last_pick = None
        self.job: RefineJob | None = None
        self.refine_status = ""
        self.export_status = ""
        self._item_gui: list = []
        self._h: dict = {}
        try:
            self.server.scene.set_up_direction("+y")
            _light(self.server.scene)
            self.server.gui.configure_theme(control_width="large", show_share_button=False)
            with self._lock:
                for item in items:
                    self._append(item)
                self._build_global_panel()
                self._place()
                self._frame_cameras()
                self.server.scene.on_click()(self._on_click)
                self._build_item_panel()
                self._recolor_all()
        except BaseException:
            stop_server(self.server)
            raise
        self.watcher = Watcher(lambda: list(self.items), self._replace_item, poll).start() if poll else None

    # -- lifetime ------------------------------------------------------------------------------

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.server.get_port()}/"

    def stop(self) -> None:
        """Stop live reload and the server (a running refinement finishes its thread on its own)."""
        if self.watcher is not None:
            self.watcher.stop()
        stop_server(self.server)

    # -- items ---------------------------------------------------------------------------------

    def _unique_name(self, name: str) -> str:
        taken = {i.name for i in self.items}
        candidate, k = name, 2
        while candidate in taken:
            candidate, k = f"{name} ({k})", k + 1
        return candidate

    def _append(self, item: Item) -> int:
        item.name = self._unique_name(item.name)
        key = len(self.scenes)
        self.items.append(item)
        self.scenes.append(ItemScene(self.server.scene, key, item))
        self.clicks.append({})
        self.scrub.append(None)
        self.parts_visible.append([True] * len(item.label_names))
        return key

    def add_item(self, item: Item, focus: bool = True) -> int:
        """Show one more item (e.g. a refined run); return its index."""
        with self._lock:
            index = self._append(item)
            self._h["show"].options = [i.name for i in self.items]
            self._place()
            self._frame_cameras()
            self._recolor(index)
            if focus:
                self.set_active(index)
            self._update_switcher()
            return index

    def _replace_item(self, index: int, fresh: Item) -> None:
        """A new version of a run (live reload)."""
        with self._lock:
            old = self.items[index]
            fresh.name = old.name
            self.items[index] = fresh
            if fresh.V.shape != old.V.shape or not np.array_equal(fresh.F, old.F):
                self.clicks[index] = {}
            self.scenes[index].set_item(fresh)
            self.scenes[index].show_clicks(self.clicks[index])
            if self.scrub[index] is not None and self.scrub[index] >= len(fresh.snapshots):
                self.scrub[index] = None
            self._recolor(index)
            if index == self.active:
                self._refresh_item_panel()
                self._update_share()

    def shown_values(self, index: int) -> np.ndarray | None:
        """Probabilities on screen for item ``index``: the scrubbed snapshot, or the latest."""
        item = self.items[index]
        k = self.scrub[index]
        if k is not None and k < len(item.snapshots):
            return item.snapshots[k][1]
        return item.p

    # -- scene ---------------------------------------------------------------------------------

    def _place(self) -> None:
        n = len(self.items)
        for k, s in enumerate(self.scenes):
            if self.layout == LAYOUTS[0]:
                s.place(((k - (n - 1) / 2) * SPACING, 0.0, 0.0), True)
            else:
                s.place((0.0, 0.0, 0.0), k == self.active)
            s.set_label(self.items[k].name if n > 1 else None)

    def _frame_cameras(self) -> None:
        """Initial camera (and "reset view"): all items in sight, from the front and a little above."""
        width = SPACING * (len(self.items) - 1) if self.layout == LAYOUTS[0] else 0.0
        distance = 2.7 + 0.9 * width
        camera = self.server.initial_camera
        camera.position = (0.0, 0.35 * distance, distance)
        camera.look_at = (0.0, 0.0, 0.0)
        camera.up = (0.0, 1.0, 0.0)

    def _recolor(self, index: int) -> None:
        self.scenes[index].show_values(self.shown_values(index), self.mode, self.threshold)

    def _recolor_all(self) -> None:
        """Recolour every item; a burst of slider events renders only the latest state."""
        self._generation += 1
        generation = self._generation
        with self._lock:
            if generation != self._generation:
                return  # a newer request is waiting for the lock and will render
            for index in range(len(self.items)):
                self._recolor(index)
            self._update_share()

    # -- clicks --------------------------------------------------------------------------------

    def _on_click(self, event) -> None:
        self.handle_ray(event.ray_origin, event.ray_direction)

    def handle_ray(self, origin, direction):
        """What a click on the page does: pick the nearest item's vertex, then look or mark it.

        Returns the (item index, :class:`~hl.viewer.picking.Pick`) hit, or None.
        """
        with self._lock:
            hits = [(k, s.pick(origin, direction)) for k, s in enumerate(self.scenes)]
            hits = [(k, h) for k, h in hits if h is not None]
            if not hits:
                return None
            index, pick = min(hits, key=lambda hit: hit[1].distance)
            self.last_pick = (index, pick)
            if index != self.active:
                self.set_active(index)
            if self.click_mode != "look" and self.items[index].kind == RUN:
                self.mark(index, pick.vertex, "in" if self.click_mode == "mark in" else "out")
            self._update_pick()
            return index, pick

    def mark(self, index: int, vertex: int, label: str) -> None:
        """Mark ``vertex`` of item ``index`` as ``"in"`` or ``"out"`` (a later mark replaces an earlier one)."""
        if label not in ("in", "out"):
            raise ValueError(label)
        with self._lock:
            clicks = self.clicks[index]
            clicks.pop(vertex, None)
            clicks[vertex] = label
            self.scenes[index].show_clicks(clicks)
            self._update_clicks()

    def _undo_click(self, _=None) -> None:
        with self._lock:
            clicks = self.clicks[self.active]
            if clicks:
                clicks.pop(next(reversed(clicks)))
            self.scenes[self.active].show_clicks(clicks)
            self._update_clicks()

    def _clear_clicks(self, _=None) -> None:
        with self._lock:
            self.clicks[self.active] = {}
            self.scenes[self.active].show_clicks({})
            self._update_clicks()

    # -- refinement ----------------------------------------------------------------------------

    def refine(self, iterations: int | None = None) -> RefineJob | None:
        """Start refining the item in focus with its clicks (what the "Refine" button does).

        Returns the job, or None when it could not start (the reason is in the panel's status line).
        """
        with self._lock:
            index = self.active
            item = self.items[index]
            iterations = int(self._h["iterations"].value if iterations is None else iterations)
            problem = self._refine_problem(item)
            if problem is None and iterations < 0:
                problem = "guided iterations must be 0 or more"
            if problem is not None:
                self._set_refine_status(problem)
                return None
            clicks = self.clicks[index]
            include = [v for v, l in clicks.items() if l == "in"]
            exclude = [v for v, l in clicks.items() if l == "out"]
            job = RefineJob(item.path, include, exclude, iterations, self._refine_progress,
                            lambda out: self._refine_done(index, out, include, exclude), self._refine_failed)
            self.job = job
            self._set_refine_status(f"refining {item.name} ({iterations} guided iterations after the click-only ones) "
                                    f"into {job.out_dir.name} ...")
            if "progress" in self._h:
                self._h["progress"].value = 0.0
                self._h["progress"].visible = True
                self._h["refine"].disabled = True
            return job.start()

    def _refine_problem(self, item: Item) -> str | None:
        if self.job is not None and self.job.running:
            return "a refinement is already running"
        if item.kind != RUN:
            return "refinement continues a highlight run; open a run directory to refine it"
        if item.running:
            return "this run is still optimising; refine it once it has finished"
        if not (item.path / "field.json").is_file():
            return "this run has no saved field yet"
        if not self.clicks[self.active]:
            return "mark some vertices first: choose 'mark in' or 'mark out' and click on the mesh"
        return None

    def _refine_progress(self, done: int, total: int) -> None:
        if "progress" in self._h:
            self._h["progress"].value = 100.0 * done / max(total, 1)

    def _refine_done(self, source: int, out_dir: Path, include: list, exclude: list) -> None:
        with self._lock:
            try:
                item = load_item(out_dir)
            except InputError as exc:
                self._refine_failed(f"refined, but {exc}", True)
                return
            submitted = set(include) | set(exclude)  # clicks made while it ran stay for the next round
            self.clicks[source] = {v: l for v, l in self.clicks[source].items() if v not in submitted}
            self.scenes[source].show_clicks(self.clicks[source])
            self.add_item(item)
            self._set_refine_status(f"wrote {out_dir} (the source run is unchanged)")

    def _refine_failed(self, message: str, user_error: bool) -> None:
        with self._lock:
            self._set_refine_status(("could not refine: " if user_error else "internal error: ") + message)

    def _set_refine_status(self, text: str) -> None:
        self.refine_status = text
        if "refine_status" in self._h:
            self._h["refine_status"].content = text
            running = self.job is not None and self.job.running
            self._h["refine"].disabled = running
            self._h["progress"].visible = running

    # -- export --------------------------------------------------------------------------------

    def export(self, kind: str, client=None) -> Path | None:
        """Export the shown mask of the item in focus (``"mask"``, ``"mesh"`` or ``"submesh"``)."""
        with self._lock:
            item, p = self.items[self.active], self.shown_values(self.active)
            if p is None:
                self._set_export_status("this item has no probabilities to export")
                return None
            try:
                path = export_mask(kind, item.V, item.F, p, self.threshold, self.export_dir, _stem(item.name))
            except InputError as exc:
                self._set_export_status(f"could not export: {exc}")
                return None
            self._set_export_status(f"wrote {path}")
        if client is not None:
            client.send_file_download(path.name, path.read_bytes())
        return path

    def _set_export_status(self, text: str) -> None:
        self.export_status = text
        if "export_status" in self._h:
            self._h["export_status"].content = text

    # -- focus and layout ----------------------------------------------------------------------

    def set_active(self, index: int) -> None:
        """Put item ``index`` in the panel's focus."""
        with self._lock:
            if not 0 <= index < len(self.items):
                raise IndexError(index)
            self.active = index
            if self._h["show"].value != self.items[index].name:
                self._h["show"].value = self.items[index].name
            if self.layout != LAYOUTS[0]:
                self._place()
            self._build_item_panel()
            self._update_share()

    def set_threshold(self, value: float) -> None:
        with self._lock:
            self.threshold = float(value)
            if self._h["threshold"].value != self.threshold:
                self._h["threshold"].value = self.threshold
        self._recolor_all()

    def set_mode(self, mode: str) -> None:
        with self._lock:
            self.mode = mode
        self._recolor_all()

    def _update_switcher(self) -> None:
        several = len(self.items) > 1
        self._h["show"].visible = several
        self._h["layout"].visible = several

    # -- panel: always there -------------------------------------------------------------------

    def _build_global_panel(self) -> None:
        gui = self.server.gui
        gui.add_markdown("**hl view**: highlights, segmentations and edits")
        h = self._h
        h["show"] = gui.add_dropdown("Show", [i.name for i in self.items], initial_value=self.items[0].name,
                                     hint="the item the panel below is about")
        h["layout"] = gui.add_dropdown("Layout", LAYOUTS, initial_value=self.layout)
        h["show"].on_update(lambda _: self._on_show())
        h["layout"].on_update(lambda _: self._on_layout())
        self._update_switcher()
        with gui.add_folder("Highlight") as folder:
            h["highlight_folder"] = folder
            labels = list(MODE_LABELS.values())
            h["mode"] = gui.add_dropdown("Colours", labels, initial_value=MODE_LABELS[self.mode])
            h["threshold"] = gui.add_slider("Threshold", 0.0, 1.0, 0.01, self.threshold,
                                            hint="the mask is p >= threshold")
            h["share"] = gui.add_markdown("")
            h["pick"] = gui.add_markdown("")
        h["mode"].on_update(lambda _: self.set_mode(_mode_of(h["mode"].value)))
        h["threshold"].on_update(lambda _: self.set_threshold(h["threshold"].value))

    def _on_show(self) -> None:
        names = [i.name for i in self.items]
        value = self._h["show"].value
        if value in names and names.index(value) != self.active:
            self.set_active(names.index(value))

    def _on_layout(self) -> None:
        with self._lock:
            self.layout = self._h["layout"].value
            self._place()
            self._frame_cameras()

    def _update_share(self) -> None:
        item, p = self.items[self.active], self.shown_values(self.active)
        self._h["highlight_folder"].visible = item.kind != SEGMENTATION
        if p is None:
            text = ("no probabilities yet: waiting for the run's first checkpoint" if item.running
                    else "no region rides with this mesh")
        else:
            share_v, share_a = highlighted_share(item.V, item.F, mask_of(p, self.threshold))
            text = (f"**{100 * share_v:.1f}% of vertices** highlighted (p ≥ {self.threshold:.2f}), "
                    f"{100 * share_a:.1f}% of the surface area")
        self._h["share"].content = text

    def _update_pick(self) -> None:
        if self.last_pick is None:
            self._h["pick"].content = ""
            return
        index, pick = self.last_pick
        item, p = self.items[index], self.shown_values(index)
        text = f"clicked vertex **{pick.vertex}** of {item.name}"
        if p is not None:
            text += f", p = {p[pick.vertex]:.3f}"
        if item.labels is not None:
            text += f", part {item.label_names[item.labels[pick.face]]}"
        self._h["pick"].content = text

    # -- panel: the item in focus --------------------------------------------------------------

    def _build_item_panel(self) -> None:
        for handle in self._item_gui:
            handle.remove()
        self._item_gui = []
        for key in [k for k in self._h if k.startswith(_ITEM_KEYS)]:
            del self._h[key]
        item = self.items[self.active]
        if item.kind == RUN:
            self._build_run_folder(item)
            self._build_snapshot_folder(item)
            self._build_camera_folder(item)
        if item.kind == SEGMENTATION:
            self._build_parts_folder(item)
        if item.kind == STYLE:
            self._build_run_folder(item)
            self._build_style_folder(item)
        if item.kind == RUN:
            self._build_refine_folder()
        if item.p is not None:
            self._build_export_folder()
        self._refresh_item_panel()
        self._update_pick()

    def _build_run_folder(self, item: Item) -> None:
        gui, h = self.server.gui, self._h
        with gui.add_folder("Run") as folder:
            self._item_gui.append(folder)
            h["run_info"] = gui.add_markdown("")
            h["run_plot"] = gui.add_uplot((np.zeros(0), np.zeros(0)), ({"label": "iteration"}, {"label": "loss"}),
                                          title="loss", aspect=2.0, visible=False)
            with gui.add_folder("Configuration", expand_by_default=False):
                h["run_config"] = gui.add_markdown("")

    def _build_style_folder(self, item: Item) -> None:
        """A stylize run: a toggle between the style (colours on the displaced geometry) and the input."""
        gui, h = self.server.gui, self._h
        scene = self.scenes[self.active]
        with gui.add_folder("Style") as folder:
            self._item_gui.append(folder)
            h["style_input"] = gui.add_checkbox("Show the input", scene.show_input,
                                                hint="the input mesh, undisplaced and gray, instead of the style")
            h["style_info"] = gui.add_markdown("the run has not written its styled mesh yet"
                                               if item.colors is None else "")

        def toggle(_):
            with self._lock:
                scene.show_input = bool(h["style_input"].value)
                self._recolor(self.active)

        h["style_input"].on_update(toggle)

    def _build_snapshot_folder(self, item: Item) -> None:
        gui, h = self.server.gui, self._h
        with gui.add_folder("Snapshots") as folder:
            self._item_gui.append(folder)
            last = max(len(item.snapshots) - 1, 0)
            value = last if self.scrub[self.active] is None else self.scrub[self.active]
            h["snap_slider"] = gui.add_slider("Snapshot", 0, max(last, 1), 1, value, disabled=last == 0,
                                              hint="the field during the optimisation; the last one is the result")
            h["snap_info"] = gui.add_markdown("")
        h["snap_slider"].on_update(lambda _: self._on_scrub())

    def _on_scrub(self) -> None:
        with self._lock:
            if "snap_slider" not in self._h:
                return
            item = self.items[self.active]
            k = int(self._h["snap_slider"].value)
            self.scrub[self.active] = None if k >= len(item.snapshots) - 1 else k
            self._refresh_snapshot_info()
        self._recolor_all()

    def _build_camera_folder(self, item: Item) -> None:
        gui, h = self.server.gui, self._h
        scene = self.scenes[self.active]
        if "primary" not in scene.camera_nodes:
            return
        with gui.add_folder("Cameras") as folder:
            self._item_gui.append(folder)
            h["cam_primary"] = gui.add_checkbox("Primary view", scene.camera_nodes["primary"].visible)
            h["cam_sampled"] = gui.add_checkbox("Sampled views", scene.camera_nodes["sampled"].visible)
            h["cam_info"] = gui.add_markdown("")
            h["cam_look"] = gui.add_button("Look from the primary view")
        h["cam_primary"].on_update(lambda _: scene.show_cameras("primary", h["cam_primary"].value))
        h["cam_sampled"].on_update(lambda _: scene.show_cameras("sampled", h["cam_sampled"].value))
        h["cam_look"].on_click(lambda event: self.look_from_primary(event.client))

    def look_from_primary(self, client) -> None:
        """Move ``client``'s camera to the run's primary view (same position and field of view)."""
        from .cameras import run_cameras

        item, scene = self.items[self.active], self.scenes[self.active]
        primary = run_cameras(item.config)[0] if item.config else None
        if client is None or primary is None:
            return
        with client.atomic():  # position first: viser moves look_at along with it
            client.camera.fov = primary.fov
            client.camera.position = tuple(scene.offset + primary.position)
            client.camera.look_at = tuple(scene.offset)
            client.camera.up_direction = (0.0, 1.0, 0.0)

    def _build_parts_folder(self, item: Item) -> None:
        gui, h = self.server.gui, self._h
        index = self.active
        with gui.add_folder("Parts") as folder:
            self._item_gui.append(folder)
            rows = "".join(
                f'<div style="display:flex;align-items:center;gap:6px;margin:2px 0">'
                f'<span style="display:inline-block;width:14px;height:14px;border-radius:3px;'
                f'background:#{c[0]:02x}{c[1]:02x}{c[2]:02x}"></span>{_html(n)}'
                f'{"" if np.isnan(s) else f" ({100 * s:.1f}% of the area)"}</div>'
                for n, c, s in zip(item.label_names, item.label_colors, item.label_share))
            gui.add_html(f'<div style="font-size:0.85em;padding:0 0.5em">{rows}</div>')
            for k, name in enumerate(item.label_names):
                box = gui.add_checkbox(f"show {name}", self.parts_visible[index][k])
                box.on_update(lambda _, k=k, box=box: self._toggle_part(index, k, box.value))

    def _toggle_part(self, index: int, k: int, visible: bool) -> None:
        with self._lock:
            self.parts_visible[index][k] = visible
            self.scenes[index].show_part(k, visible)

    def _build_refine_folder(self) -> None:
        gui, h = self.server.gui, self._h
        with gui.add_folder("Refine by clicks") as folder:
            self._item_gui.append(folder)
            h["click_mode"] = gui.add_button_group("Clicks", CLICK_MODES)
            h["click_mode"].value = self.click_mode
            h["clicks"] = gui.add_markdown("")
            h["undo"] = gui.add_button("Undo last click")
            h["clear"] = gui.add_button("Clear clicks")
            h["iterations"] = gui.add_number("Guided iterations", DEFAULT_REFINE_ITERATIONS, min=0, max=100000, step=1,
                                             hint="iterations with the run's guidance (CLIP) after the click-only "
                                                  "ones; 0 = the clicks alone")
            h["refine"] = gui.add_button("Refine", hint="continue the optimisation with the clicks as constraints; "
                                                        "writes a new run directory beside this one")
            h["progress"] = gui.add_progress_bar(0.0, visible=False, animated=True)
            h["refine_status"] = gui.add_markdown(self.refine_status)
        h["click_mode"].on_click(lambda _: self._set_click_mode(h["click_mode"].value))
        h["undo"].on_click(self._undo_click)
        h["clear"].on_click(self._clear_clicks)
        h["refine"].on_click(lambda _: self.refine())
        running = self.job is not None and self.job.running
        h["refine"].disabled = running
        h["progress"].visible = running

    def _set_click_mode(self, mode: str) -> None:
        with self._lock:
            self.click_mode = mode

    def _build_export_folder(self) -> None:
        gui, h = self.server.gui, self._h
        with gui.add_folder("Export the mask") as folder:
            self._item_gui.append(folder)
            gui.add_markdown(f"p ≥ threshold, into `{self.export_dir.resolve()}` and your downloads")
            for kind, label in (("mask", "Mask (.npy)"), ("mesh", "Mesh with the mask (.ply)"),
                                ("submesh", "Selected submesh (.ply)")):
                button = gui.add_button(label)
                button.on_click(lambda event, kind=kind: self.export(kind, event.client))
            h["export_status"] = gui.add_markdown(self.export_status)

    def _refresh_item_panel(self) -> None:
        """Update the item panel's values in place (live reload must not rebuild what the user is using)."""
        item, h = self.items[self.active], self._h
        if "run_info" in h:
            h["run_info"].content = _run_summary(item)
            h["run_config"].content = "```json\n" + json.dumps(item.config, indent=1) + "\n```"
            self._refresh_plot(item)
        if "snap_slider" in h:
            last = max(len(item.snapshots) - 1, 0)
            slider = h["snap_slider"]
            slider.max = max(last, 1)
            slider.disabled = last == 0
            if self.scrub[self.active] is None and slider.value != last:
                slider.value = last
            self._refresh_snapshot_info()
        if "cam_info" in h:
            _, sampled, exact = run_cameras_of(item)
            h["cam_info"].content = (f"{len(sampled)} views: the run's view bank" if exact else
                                     f"the run drew fresh views each iteration; {len(sampled)} draws of the "
                                     f"same distribution shown")
        if "clicks" in h:
            self._update_clicks()

    def _refresh_plot(self, item: Item) -> None:
        plot = self._h["run_plot"]
        if len(item.history) < 2:
            plot.visible = False
            return
        x = np.array([r["iteration"] for r in item.history], np.float64)
        clip = item.guidance == "clip"
        y = np.array([r["similarity"] if clip else r["loss"] for r in item.history], np.float64)
        label = "CLIP similarity" if clip else "loss"
        plot.series = ({"label": "iteration"}, {"label": label, "stroke": "#4c72b0", "width": 1.5})
        plot.scales = {"x": {"time": False}}
        plot.title = label
        plot.data = (x, y)
        plot.visible = True

    def _refresh_snapshot_info(self) -> None:
        item = self.items[self.active]
        if not item.snapshots:
            self._h["snap_info"].content = "no snapshots yet"
            return
        k = self.scrub[self.active]
        k = len(item.snapshots) - 1 if k is None else k
        iteration = item.snapshots[k][0]
        total = item.total_iterations
        latest = " (latest)" if k == len(item.snapshots) - 1 else ""
        self._h["snap_info"].content = f"iteration {iteration}{f' of {total}' if total else ''}{latest}"

    def _update_clicks(self) -> None:
        if "clicks" not in self._h:
            return
        clicks = self.clicks[self.active]
        n_in = sum(1 for l in clicks.values() if l == "in")
        self._h["clicks"].content = f"marked in: **{n_in}**, out: **{len(clicks) - n_in}**"


def _light(scene) -> None:
    """Soft, matte lighting that keeps the highlight's yellow and the gray recognisable (no shadows)."""
    scene.configure_default_lights(enabled=True, cast_shadow=False)
    scene.configure_environment_map("warehouse", environment_intensity=0.5)


_ITEM_KEYS = ("run_", "snap_", "cam_", "click", "undo", "clear", "iterations", "refine", "progress", "export_",
              "style_")


def run_cameras_of(item: Item):
    from .cameras import run_cameras

    return run_cameras(item.config) if item.config else (None, [], False)


def _run_summary(item: Item) -> str:
    record = item.record or {}
    total = item.total_iterations
    status = item.status or "unknown"
    lines = [f"**prompt:** {item.prompt}" if item.guidance in (None, "clip") else f"**guidance:** {item.guidance}"]
    progress = f"iteration {item.iteration}" + (f" of {total}" if total else "")
    if item.running:
        lines.append(f"**status:** running, {progress} (updates live)")
    else:
        lines.append(f"**status:** {status}, {progress}")
    clip = (item.config or {}).get("clip")
    if clip and item.guidance in (None, "clip"):
        lines.append(f"**CLIP:** {clip}")
    origin, clicks = record.get("refined_from"), record.get("clicks")
    if isinstance(origin, dict) and origin.get("run"):
        marked = (f" with {len(clicks.get('include', []))} vertices marked in, {len(clicks.get('exclude', []))} out"
                  if isinstance(clicks, dict) else "")
        lines.append(f"**refined from:** {origin['run']}{marked}")
    if record.get("mesh"):
        lines.append(f"**mesh:** {record['mesh']}")
    return "  \n".join(lines)


def _mode_of(label: str) -> str:
    return next(mode for mode, text in MODE_LABELS.items() if text == label)


def _stem(name: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "item"


def _html(text: str) -> str:
    import html

    return html.escape(str(text))
