"""Localized stylization and composition on the cow: `style` and `compose` (the paper's two applications).

Text2Mesh (the stylizer the paper uses) is not on the package index, so this
script makes three stylizations of the whole cow itself, with numpy: bricks
whose mortar grooves are pushed in, bumpy "moss", and warped stripes. Like
Text2Mesh's output they keep the input's vertices and give each one a colour
and a displacement along its normal. The cow is Loop-subdivided first (as
stylizers do) so that the patterns have vertices to live on.

The regions are made in code, as in the other examples (no CLIP weights
needed): the head is a soft geodesic ball around the nose, the legs
everything below the belly, the body the rest. Then:

  (a) ``style``: the bricks kept only on the head (hard, and with ``--feather``);
  (b) ``compose``: stripes on the head, bricks on the body, moss on the legs.

    python examples/stylize_cow.py --out stylize_outputs
    python examples/stylize_cow.py --image docs/images/stylize_cow.png

Shell equivalents (printed at the end, with the files this writes):

    hl-edit style cow_fine.obj --style brick.ply --probabilities head.npy --feather 0.02 -o cow_brick_head.ply
    hl-edit compose cow_fine.obj --styles stripes.ply brick.ply moss.ply \\
        --probabilities head.npy body.npy legs.npy -o cow_composed.glb
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from edit_common import colors, cow_with_head_region, frame_of, save_panels

from edits import Look, compose, style, subdivide, vertex_normals
from edits.region import bbox_diagonal
from edits.styled import StyledMesh
from hl.highlighted_mesh import HighlightedMesh, write_mesh


def value_noise(points: np.ndarray, cell: float, seed: int, octaves: int = 3) -> np.ndarray:
    """Smooth random values in [0, 1] at ``points`` (n, 3): trilinear noise on a lattice, summed over octaves."""
    rng = np.random.default_rng(seed)
    total, weight = np.zeros(len(points)), 0.0
    for octave in range(octaves):
        x = points / (cell / 2 ** octave)
        base = np.floor(x).astype(np.int64)
        t = x - base
        t = t * t * (3 - 2 * t)
        lattice = rng.random((64, 64, 64))
        value = np.zeros(len(points))
        for corner in np.ndindex(2, 2, 2):
            i, j, k = ((base + corner) % 64).T
            w = np.prod(np.where(np.array(corner), t, 1 - t), axis=1)
            value += w * lattice[i, j, k]
        total += 0.5 ** octave * value
        weight += 0.5 ** octave
    return total / weight


def bricks(V: np.ndarray, N: np.ndarray, scale: float):
    """Running-bond bricks projected along each vertex's main normal axis; mortar grooves pushed in."""
    axis = np.argmax(np.abs(N), axis=1)
    plane = np.array([[2, 1], [0, 2], [0, 1]])[axis]              # the two other axes, b vertical when possible
    a = V[np.arange(len(V)), plane[:, 0]] / (2 * scale)
    b = V[np.arange(len(V)), plane[:, 1]] / scale
    row = np.floor(b)
    a = a + 0.5 * (row % 2)
    col = np.floor(a)
    mortar = (np.minimum(a - col, 1 - (a - col)) < 0.06) | (np.minimum(b - row, 1 - (b - row)) < 0.12)
    shade = np.random.default_rng(0).random(4096)[((row * 73 + col * 31 + axis * 997) % 4096).astype(int)]
    brick = np.array([0.62, 0.22, 0.14]) * (0.75 + 0.4 * shade[:, None])
    rgb = np.where(mortar[:, None], [0.78, 0.75, 0.7], np.clip(brick, 0, 1))
    return rgb, np.where(mortar, -0.35, 0.0)


def moss(V: np.ndarray, scale: float):
    """Mottled greens with bumps."""
    n = value_noise(V, 4 * scale, seed=1)
    fine = value_noise(V, scale, seed=2)
    rgb = (1 - n)[:, None] * [0.12, 0.3, 0.08] + n[:, None] * [0.45, 0.62, 0.18]
    rgb = rgb * (0.8 + 0.35 * fine[:, None])
    return np.clip(rgb, 0, 1), 0.6 * (fine - 0.5) + 0.4 * n


def stripes(V: np.ndarray, scale: float):
    """Warped black-and-cream stripes across the body."""
    warp = value_noise(V, 6 * scale, seed=3)
    s = np.sin(2 * np.pi * (V[:, 2] / (3 * scale) + 1.5 * warp))
    dark = s > 0.2
    return np.where(dark[:, None], [0.08, 0.07, 0.06], [0.93, 0.86, 0.7]), np.where(dark, 0.15, 0.0)


def regions(V: np.ndarray, head: np.ndarray) -> dict[str, np.ndarray]:
    """head (given), legs (below the belly, behind the head), body (the rest); p (n,) float32 each."""
    legs = np.clip((-0.2 - V[:, 1]) / 0.06, 0, 1) * (1 - head)
    body = np.clip(1 - head - legs, 0, 1)
    return {"head": head, "body": body.astype(np.float32), "legs": legs.astype(np.float32)}


def render_rgb(V, F, rgb, frame, resolution=420):
    from edit_common import VIEW

    from hl.raster import Rasterizer
    from hl.render import render_views

    return render_views(V, F, vertex_colors=rgb, views=[VIEW], resolution=resolution,
                        rasterizer=Rasterizer(frame.to_unit(V), F))[0]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="stylize_outputs", help="folder for the meshes (default %(default)s)")
    parser.add_argument("--image", default=None, help="where to write the figure (default OUT/stylize_cow.png)")
    parser.add_argument("--levels", type=int, default=2, help="Loop subdivisions of the cow first (default 2)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    cow = subdivide(cow_with_head_region(), args.levels, "loop")      # p rides along (subdivision matrix)
    V, F = cow.V, cow.F
    N = vertex_normals(V, F)
    scale = 0.03 * bbox_diagonal(V)                     # brick height, noise cell
    relief = 0.006 * bbox_diagonal(V)
    styles = {}
    for name, (rgb, bump) in {"brick": bricks(V, N, scale), "moss": moss(V, scale),
                              "stripes": stripes(V, scale)}.items():
        styles[name] = StyledMesh(V + (relief * bump)[:, None] * N, F, Look(vertex_colors=rgb))
        styles[name].save(out / f"{name}.ply")
    parts = regions(V, cow.p)
    write_mesh(out / "cow_fine.obj", V, F)
    for name, p in parts.items():
        np.save(out / f"{name}.npy", p)

    localized = style(cow, styles["brick"])                                          # (a)
    feathered = style(cow, styles["brick"], feather=0.02)
    composed = compose(HighlightedMesh(V, F, np.zeros(len(V), np.float32)),           # (b)
                       [styles["stripes"], styles["brick"], styles["moss"]],
                       [parts["head"], parts["body"], parts["legs"]])
    written = localized.save(out / "cow_brick_head_hard.ply") + feathered.save(out / "cow_brick_head.ply")
    written += composed.save(out / "cow_composed.glb")

    frame = frame_of(cow, zoom=0.9)
    region_rgb = colors(cow)[1]
    part_rgb = np.stack([parts["head"], parts["body"], parts["legs"]], 1) @ np.array(
        [[0.95, 0.55, 0.1], [0.3, 0.5, 0.85], [0.35, 0.7, 0.3]])
    panels = [("input, region: head", render_rgb(V, F, region_rgb, frame)),
              ("bricks (whole cow)", render_rgb(styles["brick"].V, F, styles["brick"].look.vertex_colors, frame)),
              ("style: bricks on the head", render_rgb(localized.V, F, localized.look.vertex_colors, frame)),
              ("style --feather 0.02", render_rgb(feathered.V, F, feathered.look.vertex_colors, frame)),
              ("regions: head, body, legs", render_rgb(V, F, part_rgb, frame)),
              ("stripes (whole cow)", render_rgb(styles["stripes"].V, F, styles["stripes"].look.vertex_colors, frame)),
              ("moss (whole cow)", render_rgb(styles["moss"].V, F, styles["moss"].look.vertex_colors, frame)),
              ("compose: stripes, bricks, moss", render_rgb(composed.V, F, composed.look.vertex_colors, frame))]
    image = save_panels(args.image or out / "stylize_cow.png", panels, columns=4)
    print(f"stylize: the cow with {len(V)} vertices, {len(F)} faces; head {int((cow.p >= 0.5).sum())} vertices")
    for path in written + [image]:
        print(f"  wrote {path}")
    print("shell equivalents:\n"
          f"  hl-edit style {out}/cow_fine.obj --style {out}/brick.ply --probabilities {out}/head.npy "
          f"--feather 0.02 -o cow_brick_head.ply\n"
          f"  hl-edit compose {out}/cow_fine.obj --styles {out}/stripes.ply {out}/brick.ply {out}/moss.ply "
          f"--probabilities {out}/head.npy {out}/body.npy {out}/legs.npy -o cow_composed.glb")


if __name__ == "__main__":
    main()
