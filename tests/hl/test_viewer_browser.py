"""hl view in a real browser: Debian's Chromium, headless, WebGL through SwiftShader.

One viewer and one page serve the whole module. The page must show the mesh in the highlight
colour, the threshold slider must change the share it reports and the colours on screen, a click on
the rendered mesh must register the vertex under the cursor (checked against a ray cast made here
from the browser's camera), and the Refine button must write a new run. Skipped only where Chromium
or playwright are missing.
"""

from __future__ import annotations

import hashlib
import math
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

import hl

pytest.importorskip("viser")
sync_api = pytest.importorskip("playwright.sync_api")

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not Path(CHROMIUM).is_file():
    pytest.skip("chromium is not installed", allow_module_level=True)

ARGS = ["--no-sandbox", "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--no-first-run", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
WIDTH, HEIGHT = 1100, 700
#: The scene shows left of this column; the control panel floats on the right.
SCENE_RIGHT = 680


def _wait(condition, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = condition()
        if value:
            return value
        time.sleep(0.25)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def _highlight_pixels(image: np.ndarray) -> np.ndarray:
    """Pixels in the highlighter's yellow-green (204, 255, 0) under any of the viewer's lighting."""
    r, g, b = (image[..., k].astype(int) for k in range(3))
    return (g > 150) & (g - b > 80) & (r - b > 50) & (g >= r)


def _gray_pixels(image: np.ndarray) -> np.ndarray:
    r, g, b = (image[..., k].astype(int) for k in range(3))
    return (np.abs(r - g) < 14) & (np.abs(g - b) < 14) & (r > 60) & (r < 215)


def _digest(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A TargetGuidance run fitted to a soft top-to-bottom ramp (so thresholds give different masks)."""
    folder = tmp_path_factory.mktemp("viewer-browser")
    mesh = trimesh.creation.icosphere(subdivisions=3)
    mesh.vertices *= [1.0, 0.7, 0.5]
    mesh_path = folder / "blob.obj"
    mesh.export(mesh_path)
    V = hl.load_mesh(mesh_path).V
    target = np.clip(0.5 + V[:, 1] / 0.7, 0, 1).astype(np.float32)
    config = hl.preset("paper")
    config.optim.iterations, config.optim.lr = 40, 3e-3
    config.views.bank_size, config.views.primary_view, config.render.resolution = 16, (0.3, 0.2), 64
    hl.highlight(mesh_path, config=config, guidance=hl.TargetGuidance(target), run_dir=folder / "ramp", progress=False)
    return folder / "ramp"


@pytest.fixture(scope="module")
def viewer(run_dir, tmp_path_factory):
    from hl.viewer import Viewer, load_item

    v = Viewer([load_item(run_dir)], port=None, export_dir=tmp_path_factory.mktemp("exports"), poll=None)
    yield v
    v.stop()


@pytest.fixture(scope="module")
def page(viewer):
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
        page.goto(viewer.url)
        _wait(lambda: _highlight_pixels(screenshot(page)).sum() > 500, 60, "the mesh to render")
        yield page
        browser.close()


def screenshot(page) -> np.ndarray:
    from io import BytesIO

    from PIL import Image

    return np.asarray(Image.open(BytesIO(page.screenshot())).convert("RGB"))[:, :SCENE_RIGHT]


def test_the_page_shows_the_mesh_in_the_highlight_colour(page):
    image = screenshot(page)
    highlight, gray = _highlight_pixels(image), _gray_pixels(image)
    assert highlight.sum() > 2000 and gray.sum() > 2000
    # over a light background: the top corners of the scene are empty
    corner = image[HEIGHT - 60:HEIGHT - 20, SCENE_RIGHT - 120:SCENE_RIGHT - 20]
    assert corner.min() > 220
    # the highlight sits above the gray, as the run's top region does
    rows = np.arange(image.shape[0])[:, None]
    assert (rows * highlight).sum() / highlight.sum() < (rows * gray).sum() / gray.sum()


def test_moving_the_threshold_in_the_page_changes_the_share_shown(page, viewer):
    p = viewer.items[0].p
    _, seen_v = _camera_view(viewer)
    before = _highlight_pixels(screenshot(page)).sum()
    start = 100 * (p >= 0.5).mean()
    sync_api.expect(page.get_by_text(f"{start:.1f}% of vertices")).to_be_visible()
    # Move to the threshold that recolours most of what the camera sees: the short fit's p is far from
    # its ramp and differs between CPUs, and a threshold that moves many vertices on the far side moves
    # few pixels.
    steps = np.arange(1, 100) / 100
    in_sight = np.array([(p[seen_v] >= t).sum() for t in steps])
    wanted = steps[np.argmax(np.abs(in_sight - (p[seen_v] >= 0.5).sum()))]
    assert viewer.threshold == 0.5
    # Click the slider's track, as a mouse user does. (Arrow keys on the focused slider also reach
    # viser's keyboard camera controls, which turn the camera while a key is down.)
    track = page.locator(".mantine-Slider-track").first.bounding_box()
    page.mouse.click(track["x"] + wanted * track["width"], track["y"] + track["height"] / 2)
    _wait(lambda: abs(viewer.threshold - wanted) < 0.025, 20, "the threshold to reach the server")
    threshold = viewer.threshold
    assert float(page.get_by_role("slider").first.get_attribute("aria-valuenow")) == threshold
    share = 100 * (p >= threshold).mean()
    sync_api.expect(page.get_by_text(f"{share:.1f}% of vertices")).to_be_visible()
    expected = (p[seen_v] >= threshold).sum() / (p[seen_v] >= 0.5).sum()  # highlighted in sight, after / before
    assert abs(expected - 1) >= 0.2, "the fixture's run should have a soft region in sight"
    # the highlighted pixels move at least half as far as the highlighted vertices in sight
    bound, seen = before * (1 + (expected - 1) / 2), []

    def recoloured():
        seen.append(int(_highlight_pixels(screenshot(page)).sum()))
        return seen[-1] > bound if expected > 1 else 0 < seen[-1] < bound

    # the page parses the new mesh asynchronously, in software WebGL: allow a loaded machine a minute
    try:
        _wait(recoloured, 60, "the mesh to be recoloured")
    except AssertionError as error:
        raise AssertionError(f"{error}: {before} highlight pixels before, then {seen[-3:]}, wanted past "
                             f"{bound:.0f} ({expected:.2f} as many highlighted vertices in sight)") from None


def _settled_camera(client, quiet: float = 1.0, timeout: float = 30.0):
    """The client's camera once its pose, field of view and image size have not changed for ``quiet`` seconds."""
    def state():
        c = client.camera
        return (tuple(np.round(c.wxyz, 6)), tuple(np.round(c.position, 6)), round(c.fov, 6), c.image_width,
                c.image_height)

    last, since, end = state(), time.monotonic(), time.monotonic() + timeout
    while time.monotonic() < end:
        time.sleep(0.2)
        now = state()
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet:
            break
    return client.camera


def _camera_view(viewer) -> tuple[np.ndarray, np.ndarray]:
    """Where the page's camera, once settled, puts each vertex of the first item, and which ones it sees.

    Returns (n, 2) float pixel positions and the indices of the vertices that a ray cast from the eye
    hits first, well inside the scene area. (The page may still be sizing its canvas at first: this
    projects with the camera it keeps.)
    """
    from viser.transforms import SO3

    cam = _settled_camera(next(iter(viewer.server.get_clients().values())))
    R, eye = SO3(cam.wxyz).as_matrix(), np.asarray(cam.position)
    w, h = cam.image_width, cam.image_height
    f = (h / 2) / math.tan(cam.fov / 2)
    scene = viewer.scenes[0]
    world = scene.U + scene.offset
    local = (world - eye) @ R  # camera frame: x right, y down, z forward (OpenCV, as viser reports it)
    pixels = np.stack([local[:, 0] / local[:, 2] * f + w / 2, local[:, 1] / local[:, 2] * f + h / 2], axis=1)
    mesh = trimesh.Trimesh(world, viewer.items[0].F, process=False)
    direction = world - eye
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    hit, ray, _ = mesh.ray.intersects_location(np.repeat(eye[None], len(world), 0), direction, multiple_hits=False)
    first = np.full(len(world), np.inf)
    first[ray] = np.linalg.norm(hit - world[ray], axis=1)
    inside = (local[:, 2] > 0) & (pixels[:, 0] > 40) & (pixels[:, 0] < SCENE_RIGHT - 40) & \
             (pixels[:, 1] > 40) & (pixels[:, 1] < HEIGHT - 40)
    return pixels, np.flatnonzero((first < 1e-4) & inside)


def test_a_click_on_the_mesh_registers_the_vertex_under_the_cursor(page, viewer):
    pixels, seen = _camera_view(viewer)
    # a vertex that the camera sees, near the middle of what it sees
    centre = pixels[seen].mean(axis=0)
    chosen = int(seen[np.argmin(np.linalg.norm(pixels[seen] - centre, axis=1))])

    page.get_by_role("button", name="mark in").click()
    _wait(lambda: viewer.click_mode == "mark in", 10, "the click mode")
    page.mouse.click(float(pixels[chosen, 0]), float(pixels[chosen, 1]))
    index, pick = _wait(lambda: viewer.last_pick, 20, "the click to arrive")
    assert index == 0 and pick.vertex == chosen
    assert viewer.clicks[0] == {chosen: "in"}
    sync_api.expect(page.get_by_text(f"clicked vertex {chosen} of ramp")).to_be_visible()
    sync_api.expect(page.get_by_text("marked in: 1, out: 0")).to_be_visible()


def test_the_refine_button_writes_a_new_run_and_shows_it(page, viewer, run_dir):
    before = _digest(run_dir)
    if not viewer.clicks[0]:  # the click test marks a vertex; alone, mark one here
        viewer.mark(0, int(np.argmin(viewer.items[0].p)), "in")
    (vertex,) = viewer.clicks[0]
    viewer._h["iterations"].value = 40
    page.get_by_role("button", name="Refine", exact=True).click()
    _wait(lambda: len(viewer.items) == 2, 180, "the refined run")
    out = run_dir.parent / "ramp-refined-1"
    assert viewer.items[1].path == out and (out / "probabilities.npy").is_file()
    assert np.load(out / "probabilities.npy")[vertex] >= 0.5
    assert _digest(run_dir) == before
    sync_api.expect(page.get_by_text(f"wrote {out}", exact=False)).to_be_visible()
