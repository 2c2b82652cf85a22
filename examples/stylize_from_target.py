"""Fit the style field to a known style through the renderer, then keep it on the head (no CLIP weights needed).

``hl stylize`` optimises a style field (colour + displacement along the
normal, Text2Mesh's method) against CLIP. This script swaps CLIP for
``StyleTargetGuidance``: a known style (stripes and spots of colour, and
ridges pushed out of the surface) is rendered through the same views as the
fit, and the loss is image-space, so no weights are needed. It checks that the
field, the displaced-geometry renderer, the views and the optimiser recover a
style, colour and relief, from 2D images, which is what CLIP supplies in a real
run. Then, as the paper's pipeline does with a style made by ``hl stylize``,
``hl-edit style`` keeps the fitted style only on a region (the head).

    python examples/stylize_from_target.py [-o runs/cow-style-target] [--image docs/images/stylize_from_target.png]

Shell equivalent of the last step (with the files this writes):

    hl-edit style cow.obj --style runs/cow-style-target/styled.ply --probabilities head.npy -o cow_head_styled.ply
"""

import argparse
import math
from pathlib import Path

import numpy as np
import pymeshlab

import hl
from hl.atomic import write_bytes_atomic
from hl.highlighted_mesh import HighlightedMesh
from hl.normalize import Normalizer
from hl.render import new_figure, render_views, save_figure, tile
from hl.stylize.render import vertex_normals


def known_style(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Colours (n, 3) and a displacement (n,) in mesh units: stripes, spots and ridges on the cow."""
    u = Normalizer.fit(V).to_unit(V)
    stripes = 0.5 + 0.5 * np.sin(2 * math.pi * 2.5 * (u[:, 0] + 0.3 * u[:, 1]))
    spots = np.clip(np.sin(2 * math.pi * 3 * u[:, 1]) * np.sin(2 * math.pi * 3 * u[:, 2]), 0, 1)
    colors = np.stack([0.85 - 0.55 * stripes, 0.35 + 0.35 * stripes, 0.2 + 0.6 * spots], axis=1)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    ridges = np.clip(np.sin(2 * math.pi * 4 * u[:, 0]), 0, 1) ** 2
    return np.clip(colors, 0, 1), 0.01 * diag * ridges


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", default="runs/cow-style-target")
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--resolution", type=int, default=160)
    parser.add_argument("--lr", type=float, default=5e-3,
                        help="Adam's starting rate (Text2Mesh's 5e-4 suits CLIP's loss; an image loss fits far "
                             "faster at 5e-3, see docs/stylize.md)")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (default: torch's own)")
    parser.add_argument("--image", default=None, help="also save the picture here (PNG)")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args()

    mesh = hl.load_mesh(Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "cow.obj")
    V, F = mesh.V, mesh.F
    colors, displacement = known_style(V)

    config = hl.style_preset("paper", threads=args.threads)
    config.optim.iterations, config.optim.lr = args.iterations, args.lr
    config.render.resolution = args.resolution
    config.views.primary_view = (math.pi / 2, 0.3)  # looking at the cow's side
    result = hl.stylize(mesh, config=config, guidance=hl.StyleTargetGuidance(colors, displacement),
                        run_dir=args.output, overwrite=args.overwrite)
    rmse = float(np.sqrt(np.mean((result.colors - colors) ** 2)))
    corr = float(np.corrcoef(result.displacement, displacement)[0, 1])
    print(f"colour RMSE {rmse:.3f}, displacement correlation {corr:.3f} (all vertices, seen or not)")

    # the paper's pipeline: keep the style on the head only (hl-edit style), the rest stays the input
    from edits import style

    horn = V[np.argmax(V[:, 1])]
    head = (np.linalg.norm(V - horn, axis=1) < 0.3 * np.ptp(V, axis=0).max()).astype(np.float32)
    out = Path(args.output)
    np.save(out / "head.npy", head)
    kept = style(HighlightedMesh(V, F, head), out / "styled.ply")
    kept.save(out / "cow_head_styled.ply")

    target_V = V + displacement[:, None] * vertex_normals(V, F)
    views = [(math.pi / 2, 0.3), (math.pi / 4, 0.2), (0.0, 0.2)]
    rows = [render_views(target_V, F, colors, views=views, resolution=256),
            render_views(result.V, F, result.color_bytes, views=views, resolution=256),
            render_views(kept.V, F, kept.look.vertex_rgb(F, len(V)), views=views, resolution=256)]
    grid = np.concatenate([tile(images, 3) for images in rows], axis=0)
    fig = new_figure((grid.shape[1] / 100, grid.shape[0] / 100 + 0.7))
    ax = fig.add_axes((0, 0, 1, grid.shape[0] / (grid.shape[0] + 70)))
    ax.imshow(grid)
    ax.axis("off")
    fig.suptitle(f"known style (top), the style field fitted to it through the renderer (middle; "
                 f"StyleTargetGuidance, no CLIP, {result.iterations_done} iterations, lr {args.lr:g}),\n"
                 f"and hl-edit style keeping it on the head (bottom)", fontsize=10, y=0.995)
    picture = out / "target_vs_fitted.png"
    save_figure(picture, fig)
    if args.image:
        Path(args.image).parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(args.image, picture.read_bytes())
    print(f"top: target, middle: fitted, bottom: kept on the head -> {args.image or picture}")


if __name__ == "__main__":
    main()
