#!/usr/bin/env python
"""The screenshots of docs/viewer.md, taken from the real page in headless Chromium.

Makes a run on the cow that ships with pymeshlab (TargetGuidance fitted to its head, as
``examples/target_guidance_cow.py`` does, so no CLIP weights are needed), refines it by clicks
through the page, and segments the cow with ``examples/segment_cow.py``; then opens each in
``hl view`` and saves what the browser shows.

    python docs/viewer_screenshots.py [--out docs/images] [--work /tmp/hl-viewer-shots]

Needs the dev extra (playwright) and Chromium (``apt install chromium``).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_ARGS = ["--no-sandbox", "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-first-run", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def cow_run(work: Path) -> Path:
    import pymeshlab

    import hl

    run = work / "cow-head"
    if (run / "probabilities.npy").is_file():
        return run
    mesh = hl.load_mesh(Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "cow.obj")
    V = mesh.V
    horn = V[np.argmax(V[:, 1])]
    target = (np.linalg.norm(V - horn, axis=1) < 0.3 * np.ptp(V, axis=0).max()).astype(np.float32)
    config = hl.preset("paper")
    config.optim.iterations, config.optim.lr = 300, 2e-3
    config.views.primary_view = (math.pi / 2, 0.3)
    config.views.bank_size = 64
    config.render.resolution = 160
    hl.highlight(mesh, object="cow", region="head", config=config, guidance=hl.TargetGuidance(target), run_dir=run,
                 overwrite=True)
    return run


def cow_segmentation(work: Path) -> Path:
    out = work / "cow_segmentation"
    if not (out / "labels.json").is_file():
        subprocess.run([sys.executable, str(ROOT / "examples" / "segment_cow.py"), "-o", str(out)], check=True)
    return out


def wait_rendered(page, seconds: float = 4.0) -> None:
    # viser's notice that WebGL runs in software (SwiftShader here; absent on a desktop with a GPU)
    page.add_style_tag(content="#webgl-software-rendering { display: none !important; }")
    page.wait_for_timeout(int(seconds * 1000))


def look(viewer, position, target=(0.0, 0.0, 0.0)) -> None:
    for client in viewer.server.get_clients().values():
        client.camera.position = position  # first: viser moves look_at along with the position
        client.camera.look_at = target
        client.camera.up_direction = (0.0, 1.0, 0.0)


def spread(candidates: np.ndarray, U: np.ndarray, k: int) -> list:
    """``k`` of ``candidates`` far apart from each other (farthest-point sampling)."""
    chosen = [int(candidates[0])]
    while len(chosen) < min(k, len(candidates)):
        gap = np.min(np.linalg.norm(U[candidates][:, None] - U[chosen][None], axis=2), axis=1)
        chosen.append(int(candidates[np.argmax(gap)]))
    return chosen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(ROOT / "docs" / "images"))
    parser.add_argument("--work", default="/tmp/hl-viewer-shots")
    args = parser.parse_args()
    out, work = Path(args.out), Path(args.work)
    work.mkdir(parents=True, exist_ok=True)

    from playwright.sync_api import sync_playwright

    from hl.viewer import Viewer, load_item

    run = cow_run(work)
    seg = cow_segmentation(work)
    for old in work.glob("cow-head-refined-*"):
        import shutil

        shutil.rmtree(old)

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 860})

        # 1. a run: highlight, loss curve, the primary view and the sampled cameras
        viewer = Viewer([load_item(run)], export_dir=work, poll=None)
        page.goto(viewer.url)
        wait_rendered(page)
        viewer._h["cam_sampled"].value = True
        viewer._h["cam_primary"].value = True
        look(viewer, (-3.2, 1.5, 2.2), (-0.35, 0.0, 0.0))
        page.wait_for_timeout(2500)
        page.screenshot(path=str(out / "viewer.png"))
        print("wrote", out / "viewer.png")

        # 2. refine by clicks: mark the neck "in" through the page's modes, press Refine, compare
        viewer._h["cam_sampled"].value = False
        viewer._h["cam_primary"].value = False
        item, scene = viewer.items[0], viewer.scenes[0]
        U = scene.U
        # "in": the neck behind the head, spread out; "out": the horn tips
        neck = spread(np.where((item.p < 0.5) & (U[:, 2] > 0.2) & (U[:, 2] < 0.45) & (U[:, 1] > -0.1))[0], U, 10)
        horns = np.where(item.p >= 0.5)[0]
        horns = spread(horns[np.argsort(-U[horns, 1])][:40], U, 4)
        for v in neck:
            viewer.mark(0, int(v), "in")
        for v in horns:
            viewer.mark(0, int(v), "out")
        look(viewer, (2.6, 0.9, 1.6), (0.0, 0.1, 0.3))
        page.get_by_role("button", name="mark in").click()
        page.wait_for_timeout(2000)
        page.screenshot(path=str(out / "viewer_clicks.png"))
        print("wrote", out / "viewer_clicks.png")
        viewer._h["iterations"].value = 150
        page.get_by_role("button", name="Refine", exact=True).click()
        deadline = time.monotonic() + 600
        while len(viewer.items) < 2 and time.monotonic() < deadline:
            time.sleep(1)
        look(viewer, (3.0, 1.4, 3.4), (0.0, 0.0, 0.0))
        page.wait_for_timeout(2500)
        page.screenshot(path=str(out / "viewer_refined.png"))
        print("wrote", out / "viewer_refined.png", "-", viewer.refine_status)
        viewer.stop()

        # 3. a segmentation: parts with a legend and toggles
        viewer = Viewer([load_item(seg)], export_dir=work, poll=None)
        page.goto(viewer.url)
        wait_rendered(page)
        look(viewer, (2.2, 1.0, 2.0))
        page.wait_for_timeout(2000)
        page.screenshot(path=str(out / "viewer_segmentation.png"))
        print("wrote", out / "viewer_segmentation.png")
        viewer.stop()
        browser.close()


if __name__ == "__main__":
    main()
