"""Correct a wrong region by clicks (no CLIP weights needed).

A run is fitted (TargetGuidance) to a region that is wrong the way text
prompts often go wrong: the cow's head and neck, but with patches spilled
onto its back and rump, and the muzzle left out. Three clicks then go to
``hl.refine``, one at a time, each where the region is most wrong (the
misclassified vertex farthest from any correct one), saying what is true
there: "out" on the spills, "in" on the muzzle. The refinement continues the
field from the run with the run's own (wrong) guidance still pulling towards
the wrong region: the clicks have to win against it, as they would against a
CLIP run that got the region wrong. Writes both run directories and a
before/after picture, "out" clicks in red, "in" clicks in blue.

    python examples/refine_cow.py [-o runs/cow-head] [--picture docs/images/refine_cow.png]
"""

import argparse
from pathlib import Path

import numpy as np
import pymeshlab
from scipy.spatial import cKDTree

import hl
from hl.guidance import TargetGuidance
from hl.highlighted_mesh import highlight_colors
from hl.render import render_views, save_png, tile

RED, BLUE = np.array([230, 30, 30, 255], np.uint8), np.array([30, 90, 230, 255], np.uint8)


def worst_vertex(V, mask, truth):
    """The misclassified vertex farthest from every correctly classified one."""
    wrong = mask != truth
    distance, _ = cKDTree(V[~wrong]).query(V[wrong])
    return int(np.flatnonzero(wrong)[np.argmax(distance)])


def regions(V):
    """(truth, wrong region), (n,) bool: head and neck; the same with spills on the back and rump, no muzzle."""
    size = np.ptp(V, axis=0).max()
    horn = V[np.argmax(V[:, 1])]
    head = np.linalg.norm(V - horn, axis=1) < 0.3 * size
    muzzle = V[np.argmax(V[:, 2])]                       # the cow faces +z
    back = V[np.argmax(V[:, 1] - 2 * np.abs(V[:, 2]))]   # the top of the back, midway along
    rump = V[np.argmax(V[:, 1] - 2 * np.abs(V[:, 2] + 0.6))]
    spills = [np.linalg.norm(V - c, axis=1) < 0.12 * size for c in (back, rump)]
    wrong = (head | spills[0] | spills[1]) & ~(np.linalg.norm(V - muzzle, axis=1) < 0.08 * size)
    return head, wrong


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", default="runs/cow-head", help="the wrong run (the refined one goes beside it)")
    parser.add_argument("--picture", default=None, help="also save the picture here")
    parser.add_argument("--clicks", type=int, default=3)
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args()

    mesh = hl.load_mesh(Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "cow.obj")
    V, F = mesh.V, mesh.F
    truth, wrong = regions(V)

    config = hl.preset("paper")
    config.optim.iterations = 300
    config.optim.lr = 2e-3
    config.views.bank_size = 64
    config.render.resolution = 128
    config.views.primary_view = (np.pi / 2, 0.3)  # looking at the cow's side
    target = TargetGuidance(wrong.astype(np.float32))
    before = hl.highlight(mesh, config=config, guidance=target, run_dir=args.output, overwrite=args.overwrite,
                          progress=False)

    out, result = Path(f"{args.output}-refined"), before
    for k in range(args.clicks):  # one click at a time, each refinement continuing the previous one
        vertex = worst_vertex(V, result.mask, truth)
        inside = bool(truth[vertex])
        result = hl.refine(result, include=[vertex] if inside else [], exclude=[] if inside else [vertex],
                           guidance=TargetGuidance(wrong.astype(np.float32)),
                           run_dir=out if k == args.clicks - 1 else None, overwrite=args.overwrite, progress=False)
        print(f"click {k + 1}: vertex {vertex} {'in' if inside else 'out'}")
    clicks = result.field.meta["clicks"]

    def iou(mask):
        return (mask & truth).sum() / (mask | truth).sum()

    print(f"vertex IoU with the head and neck: {iou(before.mask):.3f} before, {iou(result.mask):.3f} after "
          f"{args.clicks} clicks ({args.output} -> {out})")
    size = np.ptp(V, axis=0).max()
    views = [(np.pi / 2, 0.3), (np.pi / 4, 0.5), (np.pi * 3 / 4, 0.5)]
    rows = []
    for p in (before.probabilities, result.probabilities):
        colors = highlight_colors(p)
        for ids, color in ((clicks["include"], BLUE), (clicks["exclude"], RED)):
            if ids:
                colors[np.concatenate(cKDTree(V).query_ball_point(V[ids], 0.02 * size)).astype(int)] = color
        rows.append(tile(render_views(V, F, colors, views=views, resolution=256), 3))
    picture = np.concatenate(rows, axis=0)
    for path in [out / "before_after.png"] + ([Path(args.picture)] if args.picture else []):
        path.parent.mkdir(parents=True, exist_ok=True)
        save_png(path, picture)
        print(f"top: the wrong run, bottom: after the clicks (out red, in blue) -> {path}")


if __name__ == "__main__":
    main()
