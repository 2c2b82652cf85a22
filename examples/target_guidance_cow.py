"""Fit the field to a known region through the renderer (no CLIP weights needed).

TargetGuidance renders known per-vertex probabilities through the same
views and optimises the field with an image-space loss: a check that the
field, renderer, view sampling and optimiser can localise a region from a
2D signal, which is what CLIP supplies in a real run. Uses the cow that
ships with pymeshlab; writes a run directory and a picture.

    python examples/target_guidance_cow.py [-o runs/cow-target]
"""

import argparse
from pathlib import Path

import numpy as np
import pymeshlab

import hl
from hl.guidance import TargetGuidance
from hl.highlighted_mesh import highlight_colors
from hl.render import render_views, save_png, tile


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", default="runs/cow-target")
    parser.add_argument("--iterations", type=int, default=600)
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args()

    mesh = hl.load_mesh(Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "cow.obj")
    # the target: the head, i.e. everything within a ball around the tip of the highest horn
    V = mesh.V
    horn = V[np.argmax(V[:, 1])]
    target = (np.linalg.norm(V - horn, axis=1) < 0.3 * np.ptp(V, axis=0).max()).astype(np.float32)

    config = hl.preset("paper")
    config.optim.iterations = args.iterations
    config.optim.lr = 2e-3
    config.views.primary_view = (np.pi / 2, 0.3)  # looking at the cow's side
    result = hl.highlight(mesh, config=config, guidance=TargetGuidance(target), run_dir=args.output,
                          overwrite=args.overwrite)
    iou = (result.mask & (target > 0.5)).sum() / (result.mask | (target > 0.5)).sum()
    print(f"vertex IoU with the target region: {iou:.3f}")
    views = [(np.pi / 2, 0.3), (np.pi / 4, 0.2), (0.0, 0.2)]
    target_images = render_views(V, mesh.F, highlight_colors(target), views=views, resolution=256)
    fitted_images = render_views(V, mesh.F, highlight_colors(result.probabilities), views=views, resolution=256)
    picture = np.concatenate([tile(target_images, 3), tile(fitted_images, 3)], axis=0)
    out = save_png(Path(args.output) / "target_vs_fitted.png", picture)
    print(f"top row: target, bottom row: fitted field -> {out}")


if __name__ == "__main__":
    main()
