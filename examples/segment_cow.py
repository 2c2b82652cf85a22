#!/usr/bin/env python
"""Multi-class segmentation of the cow that ships with pymeshlab: head, body, legs, tail.

Real use runs the highlighter once per class (``hl-segment cow.obj --object cow
--regions head body legs tail``). So that this example runs anywhere in
seconds without CLIP weights, it makes the four class maps in code instead:
soft, overlapping guesses of where each part is, spoilt with smooth random
errors and 15% flipped vertices, i.e. worse than what a highlighter gives.
The graph cut turns them into clean parts whose boundaries settle in the
creases (neck, leg joints, tail root).

    python examples/segment_cow.py                      # writes ./cow_segmentation/
    python examples/segment_cow.py -o out --smoothness 0.05 --picture docs/images/segmentation.png

Outputs: labels.npy, vertex_labels.npy, labels.json, segmentation.ply,
parts/{head,body,legs,tail}.ply, renders/segmentation.png (see docs/segmentation.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def class_maps(V: np.ndarray, seed: int = 0) -> tuple[np.ndarray, list]:
    """(n, 4) float32 per-vertex guesses for head, body, legs, tail (the cow faces +z, y up)."""
    x, y, z = V.T
    head = sigmoid((z - 0.52) / 0.05)
    legs = sigmoid((-0.22 - y) / 0.05) * sigmoid((0.8 + z) / 0.05)
    tail = sigmoid((-0.76 - z) / 0.03) * sigmoid((0.12 - np.abs(x)) / 0.03)
    body = np.clip(1.0 - np.maximum.reduce([head, legs, tail]) + 0.1, 0.0, 1.0)
    P = np.stack([head, body, legs, tail], axis=1)
    rng = np.random.default_rng(seed)
    freq = rng.normal(scale=6.0, size=(3, 16))
    smooth_error = np.cos(V @ freq + rng.uniform(0, 2 * np.pi, 16)) @ rng.normal(scale=0.12, size=(16, 4))
    P = np.clip(P + smooth_error, 0.0, 1.0)
    flip = rng.random(P.shape) < 0.15
    P[flip] = 1.0 - P[flip]
    return P.astype(np.float32), ["head", "body", "legs", "tail"]


def comparison_picture(path: Path, V, F, seg) -> None:
    """Argmax (top) and graph cut (bottom), three views each, one legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from hl.render import render_grid, save_figure
    from segmentation.export import class_colors
    from segmentation import connected_parts

    colors = class_colors(seg.names)
    views = np.radians([[20.0, 15.0], [90.0, 10.0], [200.0, 20.0]])
    rows = [("per-face argmax", seg.argmax), (f"graph cut (λ = {seg.smoothness:g})", seg.labels)]
    fig, axes = plt.subplots(2, 1, figsize=(9.6, 6.9))
    for ax, (title, labels) in zip(axes, rows):
        ax.imshow(render_grid(V, F, face_colors=colors[labels], views=views, resolution=320))
        n = connected_parts(labels, seg.graph.edges)[0]
        ax.set_title(f"{title}: {n} connected parts", fontsize=11)
        ax.axis("off")
    handles = [Patch(facecolor=colors[k, :3] / 255, edgecolor="k", linewidth=0.5, label=name)
               for k, name in enumerate(seg.names)]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False, fontsize=11)
    fig.subplots_adjust(left=0, right=1, top=0.95, bottom=0.07, hspace=0.12)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_figure(path, fig)


def main(argv=None) -> int:
    import pymeshlab

    import hl
    from segmentation import segment

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--out", type=Path, default=Path("cow_segmentation"))
    parser.add_argument("--smoothness", type=float, default=None, help="λ (default: the package's)")
    parser.add_argument("--picture", type=Path, default=None, help="also write an argmax-vs-graph-cut figure here")
    args = parser.parse_args(argv)

    mesh = hl.load_mesh(Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "cow.obj")
    P, names = class_maps(mesh.V)
    kwargs = {} if args.smoothness is None else {"smoothness": args.smoothness}
    seg = segment(mesh.V, mesh.F, P, names=names, **kwargs)
    seg.save(args.out)
    print(seg.summary())
    from segmentation import connected_parts

    print(f"connected parts: argmax {connected_parts(seg.argmax, seg.graph.edges)[0]}, "
          f"graph cut {seg.n_parts()}")
    for name, share in zip(seg.names, seg.area_share()):
        print(f"  {name:<5} {100 * share:5.1f}% of the surface")
    print(f"wrote {args.out}/")
    if args.picture:
        comparison_picture(args.picture, mesh.V, mesh.F, seg)
        print(f"wrote {args.picture}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
