"""The 3D scene of one item: its mesh (or its parts), name, cameras and clicked points.

Each item lives under its own frame ``/items/<k>``, whose position puts the items side by side.
Inside the frame the mesh is drawn in its normalised frame (unit bounding sphere, up axis turned
to +y, :class:`~hl.normalize.Normalizer`), the frame of the run's cameras; picking happens in the
same frame, so a click maps to the mesh's own vertex ids.
"""

from __future__ import annotations

import numpy as np

from ..normalize import Normalizer
from .cameras import run_cameras
from .colors import gray, mesh_glb, vertex_colors
from .items import SEGMENTATION, STYLE, Item
from .picking import Pick, Picker

#: Distance between the centres of items shown side by side (each fills the unit sphere).
SPACING = 2.4
PRIMARY_COLOR = (255, 120, 0)
SAMPLED_COLOR = (90, 90, 110)
#: Marker colours of clicked vertices: "in" blue, "out" red (both far from the highlight's yellow).
CLICK_COLORS = {"in": (30, 90, 255), "out": (230, 30, 30)}


class ItemScene:
    """The scene nodes of one item, and its picker.

    Parameters
    ----------
    scene : viser.SceneApi
    key : int
        Unique id of the item's frame (``/items/<key>``).
    item : Item
    """

    def __init__(self, scene, key: int, item: Item):
        self.scene, self.key = scene, key
        self.root = f"/items/{key}"
        self.frame = scene.add_frame(self.root, show_axes=False)
        self.camera_nodes: dict[str, object] = {}
        self.part_nodes: list = []
        self._picker: Picker | None = None
        self.item: Item | None = None
        #: A stylize run: show its input (geometry and gray) instead of the style.
        self.show_input = False
        self.set_item(item)

    # -- content -------------------------------------------------------------------------------

    def set_item(self, item: Item) -> None:
        """(Re)build the geometry-dependent nodes for ``item`` (a new version of a run, or another item)."""
        same_cameras = self.item is not None and self.item.config == item.config
        self.item = item
        # a stylize run in the input's frame, so that the style and the input overlay when toggled
        frame = Normalizer.fit(item.V if item.input_V is None else item.input_V, item.up)
        self.U = frame.to_unit(item.V)
        self.U_input = None if item.input_V is None else frame.to_unit(item.input_V)
        self._picker = None
        for node in self.part_nodes:
            if node is not None:
                node.remove()
        self.part_nodes = []
        if item.kind == SEGMENTATION:
            self._add_parts()
        if not same_cameras:  # a live run's new checkpoint keeps its config: keep its frustums too
            self._add_cameras()

    def show_values(self, p: np.ndarray | None, mode: str, threshold: float) -> None:
        """Colour the mesh by ``p`` (None: plain gray) in display ``mode``; segmentations keep their parts."""
        if self.item.kind == SEGMENTATION:
            return
        if self.item.kind == STYLE:  # the style's colours on its displaced geometry, or the input
            styled = self.item.colors is not None and not self.show_input
            self.show_colors(self.item.colors if styled else gray(len(self.U)), self.U if styled else self.U_input)
        else:
            self.show_colors(gray(len(self.U)) if p is None else vertex_colors(p, mode, threshold))

    def show_colors(self, colors: np.ndarray, U: np.ndarray | None = None) -> None:
        """Draw the mesh with sRGB vertex colours (n, 3) uint8 (a styled mesh's own, or those of ``p``)
        at unit-frame positions ``U`` (default: the item's own; a stylize run's input for its toggle)."""
        self.scene.add_glb(f"{self.root}/mesh", mesh_glb(self.U if U is None else U, self.item.F, colors),
                           cast_shadow=False, receive_shadow=False)

    def _add_parts(self) -> None:
        item = self.item
        for k, name in enumerate(item.label_names):
            faces = item.F[item.labels == k]
            if len(faces) == 0:
                self.part_nodes.append(None)
                continue
            used, inverse = np.unique(faces, return_inverse=True)
            self.part_nodes.append(self.scene.add_mesh_simple(
                f"{self.root}/parts/{k}", self.U[used], inverse.reshape(-1, 3),
                color=tuple(int(c) for c in item.label_colors[k]), side="double", cast_shadow=False,
                receive_shadow=False))

    def show_part(self, k: int, visible: bool) -> None:
        if k < len(self.part_nodes) and self.part_nodes[k] is not None:
            self.part_nodes[k].visible = visible

    def _add_cameras(self) -> None:
        for node in self.camera_nodes.values():
            node.remove()
        self.camera_nodes = {}
        if self.item.config is None:
            return
        primary, sampled, _ = run_cameras(self.item.config)
        if primary is None:
            return
        self.camera_nodes["primary"] = self.scene.add_camera_frustum(
            f"{self.root}/cameras/primary", fov=primary.fov, aspect=1.0, scale=0.25, thickness=0.012,
            color=PRIMARY_COLOR, wxyz=primary.wxyz, position=primary.position, visible=False)
        group = self.scene.add_frame(f"{self.root}/cameras/sampled", show_axes=False, visible=False)
        for j, pose in enumerate(sampled):
            self.scene.add_camera_frustum(f"{self.root}/cameras/sampled/{j}", fov=pose.fov, aspect=1.0, scale=0.12,
                                          thickness=0.006, color=SAMPLED_COLOR, wxyz=pose.wxyz,
                                          position=pose.position)
        self.camera_nodes["sampled"] = group

    def show_cameras(self, which: str, visible: bool) -> None:
        """Toggle the ``"primary"`` view or the ``"sampled"`` views."""
        if which in self.camera_nodes:
            self.camera_nodes[which].visible = visible

    def show_clicks(self, clicks: dict[int, str]) -> None:
        """Markers on the clicked vertices (``{vertex: "in" | "out"}``)."""
        for label, color in CLICK_COLORS.items():
            vertices = [v for v, l in clicks.items() if l == label]
            name = f"{self.root}/clicks/{label}"
            if vertices:
                self.scene.add_point_cloud(name, self.U[vertices].astype(np.float32),
                                           np.tile(np.array(color, np.uint8), (len(vertices), 1)),
                                           point_size=0.045, point_shape="circle")
            else:
                self.scene.remove_by_name(name)

    def set_label(self, text: str | None) -> None:
        """The item's name above it (None removes it)."""
        name = f"{self.root}/label"
        if text is None:
            self.scene.remove_by_name(name)
        else:
            self.scene.add_label(name, text, position=(0.0, 1.1, 0.0), anchor="bottom-center")

    # -- placement and picking -----------------------------------------------------------------

    @property
    def offset(self) -> np.ndarray:
        return np.asarray(self.frame.position, np.float64)

    def place(self, offset, visible: bool) -> None:
        self.frame.position = tuple(float(x) for x in offset)
        self.frame.visible = visible

    def pick(self, origin, direction) -> Pick | None:
        """Cast a world-space ray at this item's mesh (only while it is visible)."""
        if not self.frame.visible:
            return None
        if self._picker is None:
            self._picker = Picker(self.U, self.item.F)
        return self._picker.pick(np.asarray(origin, np.float64) - self.offset, direction)

    def remove(self) -> None:
        self.frame.remove()
