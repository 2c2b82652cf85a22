"""Results inline in a notebook: ``hl.show`` (a 3D view, and a picture) and ``hl.threshold_slider``.

::

    result = hl.highlight(mesh, object="cow", region="head")
    hl.show(result)                     # or result.show(); also a run directory, an hl-segment folder, a mesh
    picker = hl.threshold_slider(result)
    picker.value                        # the threshold the slider is at

**The 3D view is viser's standalone embedding.** The item is drawn by the same
:class:`~hl.viewer.scene.ItemScene` as ``hl view`` (same GLB, same colours) on a viser server that
lives only while the scene is serialised; ``server.scene.as_html()`` then gives one self-contained
page (viser's web client with the scene inlined, about 1 MB), shown in an iframe's ``srcdoc``.
Nothing keeps running and no port has to reach the browser, so it works where the kernel's
``localhost`` is not the browser's (Colab, a remote JupyterLab), offline, and in an exported HTML
file; and it needs no notebook extension or widget manager. (Widgets that draw with three.js
through a Jupyter extension, such as pythreejs or k3d, need that extension installed in the
front end; trimesh's notebook viewer loads three.js from a CDN; viser is already hl's viewer.)

**Every display also carries a PNG** (:func:`hl.render.render_grid`, the renderer of the
optimisation), so a front end that runs no HTML (nbconvert to Markdown or PDF, a terminal)
shows the picture, and ``HL_SHOW=png`` (or ``mode="png"``) leaves the 3D page out altogether:
what to use when an executed notebook should stay small or be read on a site that shows only
pictures (e.g. an executed copy committed for GitHub's notebook preview).

The threshold slider is an ipywidgets slider over a picture re-rendered on every move (a
cached rasteriser: tens of milliseconds); its display carries a PNG of the current state as
well, and without ipywidgets (or with ``HL_SHOW=png``) it shows the region at a few thresholds.
"""

from __future__ import annotations

import base64
import html
import io
import math
import os
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

#: Environment variable that sets the default ``mode`` of :func:`show` (``auto``, ``3d``, ``png``).
MODE_ENV = "HL_SHOW"
MODES = ("auto", "3d", "png")
#: Thresholds of the static threshold picture.
STATIC_THRESHOLDS = (0.25, 0.5, 0.75)


@dataclass
class Shown:
    """One thing to display, resolved from whatever :func:`show` was given.

    Attributes
    ----------
    item : hl.viewer.items.Item
        Geometry (file vertex order), up axis, and for segmentations the labels and class colours.
    colors : (n, 3) uint8 or None
        sRGB colour per vertex; None for a segmentation (its parts are coloured per face).
    title : str
    """

    item: object
    colors: np.ndarray | None
    title: str

    def face_colors(self) -> np.ndarray | None:
        """(m, 3) uint8 per face for a segmentation, else None."""
        item = self.item
        return None if item.labels is None else item.label_colors[item.labels]


def resolve_mode(mode: str | None = None) -> str:
    """``'3d'`` or ``'png'``: ``mode`` (default ``$HL_SHOW``, else ``auto``); ``auto`` is 3d where viser imports."""
    mode = mode or os.environ.get(MODE_ENV) or "auto"
    if mode not in MODES:
        raise InputError(f"show mode '{mode}' (from {MODE_ENV} or mode=): use one of {', '.join(MODES)}")
    viser = _importable("viser")
    if mode == "3d" and not viser:
        raise InputError("the 3D view needs viser: pip install viser (or show pictures only with mode='png')")
    return "3d" if mode == "3d" or (mode == "auto" and viser) else "png"


def _importable(name: str) -> bool:
    try:
        __import__(name)
    except ImportError:
        return False
    return True


# -- what is shown -------------------------------------------------------------------------------

def resolve(obj, threshold: float | None = None, colors=None, title: str | None = None) -> Shown:
    """Turn ``obj`` into a :class:`Shown`.

    Parameters
    ----------
    obj
        A :class:`~hl.highlighter.Highlight` (``hl.highlight``'s result), a
        :class:`~hl.highlighted_mesh.HighlightedMesh` (an edit's result; a styled one shows its
        colours), a run directory, an ``hl-segment`` folder or a mesh file (path), a
        :class:`~hl.mesh.Mesh`, ``(V, F)``, or any object with ``V``, ``F`` and ``colors``
        (n, 3) or with a ``mesh`` that has ``V`` and ``F`` (e.g. a stylization).
    threshold : float, optional
        Region shown where ``p >= threshold`` (default: the result's own threshold, else 0.5).
    colors : (n, 3|4) uint8 or float in [0, 1], optional
        Per-vertex colours that replace the region's.
    title : str, optional
        Default: the prompt, the file name, or what ``obj`` is.
    """
    from ..highlighted_mesh import highlight_colors
    from .items import Item, MESH, load_item

    config = getattr(obj, "config", None)
    if threshold is None:
        threshold = float(getattr(config, "threshold", 0.5))
    if not 0.0 <= threshold <= 1.0:
        raise InputError(f"threshold {threshold}: must lie in [0, 1]")
    if isinstance(obj, (str, os.PathLike)):
        item = load_item(obj)
        own = None
    else:
        item, own = _item_of(obj, Item, MESH)
    if colors is not None:
        own = _rgb8(colors, len(item.V))
    elif own is None and item.p is not None:
        own = highlight_colors(item.p, threshold)[:, :3]
    elif own is None and item.labels is None:
        from .colors import gray

        own = gray(len(item.V))
    if title is None:
        title = item.prompt if item.guidance in (None, "clip") and item.prompt else item.name
        if item.guidance not in (None, "clip"):
            title = f"{item.guidance} guidance, not CLIP ({item.name})"
        if item.p is not None and colors is None:
            from ..highlighted_mesh import highlighted_share

            share = highlighted_share(item.V, item.F, item.p >= threshold)[1]
            title += f" (p \u2265 {threshold:g}: {share:.1%} of the surface)"
    return Shown(item, own, title)


def _item_of(obj, Item, MESH):
    """(Item, own colours or None) of an in-memory object (see :func:`resolve`)."""
    from ..mesh import Mesh, validate_mesh

    config = getattr(obj, "config", None)
    up = getattr(config, "up", None)
    prompt = getattr(config, "prompt", None) if config is not None else None
    inner = getattr(obj, "mesh", None)
    own = getattr(obj, "colors", None)
    if inner is not None and hasattr(inner, "V") and hasattr(inner, "F") and not (hasattr(obj, "V")
                                                                                 and hasattr(obj, "F")):
        obj = inner  # a Highlight: its mesh holds the geometry (a stylization has its own, displaced)
    if isinstance(obj, tuple) and len(obj) == 2:
        obj = validate_mesh(*obj)
    if not (hasattr(obj, "V") and hasattr(obj, "F")):
        raise InputError(f"hl.show: cannot show a {type(obj).__name__} (give a highlight result, a mesh with "
                         f"probabilities, a run directory, an hl-segment folder, a mesh file or (V, F))")
    mesh = obj if isinstance(obj, Mesh) else validate_mesh(obj.V, obj.F)
    p = getattr(obj, "p", None)
    field = getattr(obj, "field", None)
    if up is None:
        up = getattr(getattr(field, "normalizer", None), "up", None) or "y"
    meta = (getattr(field, "meta", None) or {}) if field is not None else {}
    prompt = prompt or meta.get("prompt")
    guidance = meta.get("guidance")
    look = getattr(obj, "look", None)
    if own is None and look is not None and getattr(look, "kind", "none") != "none":
        own = look.vertex_rgb(mesh.F, len(mesh.V))  # a styled mesh's own colours
    if own is not None:
        own = _rgb8(own, len(mesh.V))
    name = "mesh" if mesh.source is None else Path(mesh.source).name
    if p is not None:
        p = np.asarray(p, np.float32)
    return Item(Path(name), name, MESH, mesh.V, mesh.F, up=up, p=p, prompt=prompt, guidance=guidance), own


def _rgb8(colors, n: int) -> np.ndarray:
    colors = np.asarray(colors)
    if colors.ndim != 2 or colors.shape[0] != n or colors.shape[1] not in (3, 4):
        raise InputError(f"colors: expected ({n}, 3) or ({n}, 4) per vertex, got {colors.shape}")
    rgb = colors[:, :3]
    if not np.issubdtype(rgb.dtype, np.integer):
        rgb = np.round(np.clip(rgb.astype(np.float64), 0.0, 1.0) * 255)
    return np.clip(rgb, 0, 255).astype(np.uint8)


# -- the two renderings ----------------------------------------------------------------------------

def picture(shown: Shown, n_views: int = 4, resolution: int = 256, title: bool = True) -> bytes:
    """PNG bytes: ``n_views`` renders around the item (:func:`hl.render.render_grid`), titled."""
    from ..render import render_grid

    item = shown.item
    grid = render_grid(item.V, item.F, vertex_colors=shown.colors, face_colors=shown.face_colors(),
                       n_views=n_views, resolution=resolution, up=item.up)
    return _png(grid, shown.title if title else None)


def _png(image: np.ndarray, title: str | None) -> bytes:
    """An (H, W, 3) uint8 image with ``title`` above it, as PNG bytes (a figure outside pyplot,
    so a notebook's inline backend does not show it a second time)."""
    from ..render import new_figure

    h, w = image.shape[:2]
    if title:  # wrapped to the picture's width (under 9 pixels per character at 11 points)
        title = "\n".join(textwrap.fill(line, max(20, w // 9)) for line in title.splitlines())
    head = 0 if not title else 18 * (title.count("\n") + 1) + 10
    fig = new_figure((w / 100, (h + head) / 100))
    ax = fig.add_axes((0, 0, 1, h / (h + head)))
    ax.imshow(image, interpolation="nearest")
    ax.axis("off")
    if title:
        fig.text(0.5, 1 - 4 / (h + head), title, ha="center", va="top", fontsize=11)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    return buffer.getvalue()


def _panels(images: list[np.ndarray], titles: list[str], caption: str) -> bytes:
    """Equally sized images side by side, each titled, under one caption, as PNG bytes."""
    from ..render import new_figure

    h, w = images[0].shape[:2]
    fig = new_figure((len(images) * w / 100, (h + 110) / 100))
    for k, (image, title) in enumerate(zip(images, titles)):
        ax = fig.add_axes((k / len(images), 0, 1 / len(images), h / (h + 110)))
        ax.imshow(image, interpolation="nearest")
        ax.axis("off")
        ax.set_title(title, fontsize=9)
    fig.text(0.5, 1 - 4 / (h + 110), caption, ha="center", va="top", fontsize=11)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    return buffer.getvalue()


def scene_page(shown: Shown, dark: bool = False) -> str:
    """The self-contained viser page (HTML) of the item: drawn by ``hl view``'s :class:`ItemScene`."""
    from .items import SEGMENTATION
    from .scene import ItemScene
    from .server import start_server, stop_server

    server = start_server("127.0.0.1", None)  # serialised, then stopped: nothing keeps running
    try:
        server.scene.set_up_direction("+y")
        scene = ItemScene(server.scene, 0, shown.item)
        if shown.item.kind != SEGMENTATION:
            scene.show_colors(shown.colors)
        distance = 2.1  # closer than hl view (2.7, room for its panel), turned 35 degrees to show the side
        camera = server.initial_camera
        camera.position = (distance * math.sin(math.radians(35)), 0.35 * distance,
                           distance * math.cos(math.radians(35)))
        camera.look_at = (0.0, 0.0, 0.0)
        camera.up = (0.0, 1.0, 0.0)
        return server.scene.as_html(dark_mode=dark)
    finally:
        stop_server(server)


class MeshView:
    """What :func:`show` displays: a 3D page (mode ``3d``) and a PNG, as one rich output.

    Jupyter front ends (JupyterLab, Notebook, Colab, VS Code) pick the HTML; front ends
    without HTML pick the PNG. Build one with :func:`mesh_view`.
    """

    def __init__(self, shown: Shown, mode: str, height: int = 420, n_views: int = 4, resolution: int = 256):
        self.shown, self.mode, self.height = shown, mode, height
        self.n_views, self.resolution = n_views, resolution
        self._png: bytes | None = None

    @property
    def title(self) -> str:
        return self.shown.title

    def png(self) -> bytes:
        """The picture (PNG bytes), rendered once."""
        if self._png is None:
            self._png = picture(self.shown, self.n_views, self.resolution)
        return self._png

    def html(self) -> str:
        """The 3D view: the title and an iframe holding the viser page (mode ``3d`` only)."""
        if self.mode != "3d":
            raise InputError("this view was made with mode='png': it has no 3D page")
        page = html.escape(scene_page(self.shown), quote=True)
        return (f'<div style="border:1px solid #ddd">'
                f'<div style="font:13px sans-serif;padding:4px 8px">{html.escape(self.title)}'
                f'<span style="color:#888"> \u2014 drag to turn, scroll to zoom</span></div>'
                f'<iframe srcdoc="{page}" width="100%" height="{int(self.height)}" '
                f'style="border:none;display:block"></iframe></div>')

    def _repr_mimebundle_(self, include=None, exclude=None) -> dict:
        item = self.shown.item
        bundle = {"text/plain": f"{self.title} [{len(item.V)} vertices, {len(item.F)} faces]",
                  "image/png": base64.b64encode(self.png()).decode("ascii")}
        if self.mode == "3d":
            bundle["text/html"] = self.html()
        return bundle


def mesh_view(obj, threshold: float | None = None, mode: str | None = None, colors=None, title: str | None = None,
              height: int = 420, n_views: int = 4, resolution: int = 256) -> MeshView:
    """The :class:`MeshView` that :func:`show` displays (arguments as there)."""
    return MeshView(resolve(obj, threshold, colors, title), resolve_mode(mode), height, n_views, resolution)


def show(obj, threshold: float | None = None, mode: str | None = None, colors=None, title: str | None = None,
         height: int = 420, n_views: int = 4, resolution: int = 256) -> None:
    """Display ``obj`` in the notebook: a 3D view you can turn, with a picture for front ends without one.

    Parameters
    ----------
    obj
        What to show: ``hl.highlight``'s result, a ``HighlightedMesh`` (an edit's result), a run
        directory, an ``hl-segment`` folder, a mesh file, a ``Mesh`` or ``(V, F)`` (see :func:`resolve`).
    threshold : float, optional
        Region shown where ``p >= threshold`` (default the result's threshold, else 0.5).
    mode : {'auto', '3d', 'png'}, optional
        Default ``$HL_SHOW``, else ``auto``: the 3D view (viser) with its picture where viser is
        installed, the picture only otherwise; ``png`` always the picture only.
    colors : (n, 3) array, optional
        Per-vertex colours instead of the region's.
    title : str, optional
        Caption (default: the prompt and the share highlighted, or the name).
    height : int
        Of the 3D view, pixels.
    n_views, resolution : int
        Of the picture: views around the object, pixels per view.

    Outside IPython the text summary is printed (use ``hl view`` for a 3D window there).
    """
    view = mesh_view(obj, threshold, mode, colors, title, height, n_views, resolution)
    _display(view)


def _display(obj) -> None:
    try:
        from IPython.display import display
    except ImportError:
        print(obj._repr_mimebundle_()["text/plain"])
        return
    display(obj)


# -- the threshold ---------------------------------------------------------------------------------

class ThresholdSlider:
    """The region of a result at a threshold you choose: a slider over a picture.

    Built by :func:`threshold_slider`, which displays it. ``value`` is the threshold it is at
    (setting it moves the slider). ``widget`` is the ipywidgets box, or None where the
    picture is static (no ipywidgets, or ``HL_SHOW=png``).
    """

    def __init__(self, obj, value: float = 0.5, views=None, resolution: int = 256, title: str | None = None,
                 static: bool = False):
        from ..normalize import Normalizer
        from ..raster import Rasterizer

        self.shown = resolve(obj, value)
        item = self.shown.item
        if item.p is None:
            raise InputError(f"hl.threshold_slider: {item.name} has no probabilities to threshold")
        if not 0.0 < value < 1.0:
            raise InputError(f"threshold {value}: must lie in (0, 1)")
        self.p = item.p
        self.caption = title or item.prompt or item.name
        self.views = np.radians([[35.0, 15.0], [215.0, 15.0]]) if views is None else np.asarray(views, np.float64)
        self.resolution = resolution
        self.rasterizer = Rasterizer(Normalizer.fit(item.V, item.up).to_unit(item.V), item.F)  # once: moves are cheap
        self._value = float(value)
        self.widget = None if static else self._build_widget()

    # -- pictures --

    def describe(self, threshold: float) -> str:
        """'p ≥ t: x % of the vertices, y % of the surface'."""
        from ..highlighted_mesh import highlighted_share

        item = self.shown.item
        v, a = highlighted_share(item.V, item.F, self.p >= threshold)
        return f"p \u2265 {threshold:.2f}: {v:.1%} of the vertices, {a:.1%} of the surface"

    def render(self, threshold: float) -> np.ndarray:
        """(H, W, 3) uint8: the views side by side, region at ``threshold`` highlighted."""
        from ..highlighted_mesh import highlight_colors
        from ..render import render_views, tile

        item = self.shown.item
        images = render_views(item.V, item.F, highlight_colors(self.p, threshold), views=self.views,
                              resolution=self.resolution, up=item.up, rasterizer=self.rasterizer)
        return tile(images, len(images))

    def png(self, threshold: float | None = None) -> bytes:
        """PNG bytes of the region at ``threshold`` (default the current value), captioned."""
        threshold = self._value if threshold is None else threshold
        return _png(self.render(threshold), f"{self.caption}\n{self.describe(threshold)}")

    def static_png(self, thresholds=STATIC_THRESHOLDS) -> bytes:
        """PNG bytes: the region at several thresholds side by side (the picture without ipywidgets)."""
        from ..highlighted_mesh import highlight_colors
        from ..render import render_views

        item = self.shown.item
        images = [render_views(item.V, item.F, highlight_colors(self.p, t), views=self.views[:1],
                               resolution=self.resolution, up=item.up, rasterizer=self.rasterizer)[0]
                  for t in thresholds]
        titles = [self.describe(t).replace(": ", "\n", 1).replace(", ", "\n") for t in thresholds]
        return _panels(images, titles, self.caption)

    # -- the widget --

    def _build_widget(self):
        try:
            import ipywidgets as widgets
        except ImportError:
            return None
        self._slider = widgets.FloatSlider(value=self._value, min=0.01, max=0.99, step=0.01,
                                           description="threshold", continuous_update=False,
                                           readout_format=".2f")
        self._image = widgets.Image(value=self.png(), format="png")
        self._slider.observe(self._moved, names="value")
        return widgets.VBox([self._slider, self._image])

    def _moved(self, change) -> None:
        self._value = float(change["new"])
        self._image.value = self.png()

    @property
    def value(self) -> float:
        """The threshold the slider is at."""
        return self._value

    @value.setter
    def value(self, threshold: float) -> None:
        if not 0.0 < threshold < 1.0:
            raise InputError(f"threshold {threshold}: must lie in (0, 1)")
        if self.widget is not None:
            self._slider.value = float(threshold)  # re-renders through _moved
        self._value = float(threshold)

    def _repr_mimebundle_(self, include=None, exclude=None) -> dict:
        if self.widget is None:
            return {"text/plain": f"{self.caption}: the region at thresholds {', '.join(map(str, STATIC_THRESHOLDS))}",
                    "image/png": base64.b64encode(self.static_png()).decode("ascii")}
        bundle = dict(self.widget._repr_mimebundle_())  # the widget where widgets run, the picture elsewhere
        bundle["image/png"] = base64.b64encode(self.png()).decode("ascii")
        bundle["text/plain"] = f"{self.caption}: {self.describe(self._value)}"
        return bundle

    def __repr__(self) -> str:
        return f"ThresholdSlider(value={self._value:.2f})"


def threshold_slider(obj, value: float = 0.5, mode: str | None = None, views=None, resolution: int = 256,
                     title: str | None = None) -> ThresholdSlider:
    """Display a threshold slider over a picture of ``obj``'s region, and return it.

    Parameters
    ----------
    obj
        Anything with probabilities that :func:`show` takes.
    value : float
        Starting threshold, in (0, 1).
    mode : {'auto', '3d', 'png'}, optional
        ``png`` (or ``$HL_SHOW=png``) shows the static picture (the region at 0.25, 0.5 and
        0.75) instead of the slider; so does a Python without ipywidgets.
    views : (k, 2) array of (azimuth, elevation) radians, optional
    resolution : int
    title : str, optional

    Returns
    -------
    ThresholdSlider
        ``.value`` is the threshold chosen (``value`` where the picture is static).
    """
    mode = mode or os.environ.get(MODE_ENV) or "auto"
    if mode not in MODES:
        raise InputError(f"show mode '{mode}' (from {MODE_ENV} or mode=): use one of {', '.join(MODES)}")
    slider = ThresholdSlider(obj, value, views, resolution, title, static=mode == "png")
    _display(slider)
    return slider
