"""TargetGuidance recovery of ground-truth parts, and what the field budget changes.

For each labelled mesh in ../shared/data/labelled (PSB Human: annotator 0's
second-largest segment; L-PSB airplanes: the wings), the field is fitted
through the renderer to the part (TargetGuidance) and scored by vertex IoU
at p >= 0.5. With ``--both-modes`` each mesh is also fitted in the exact
mode (every vertex, every iteration) and the table adds the IoU there and
the mean per-pixel difference of the rendered probability between the
anchor gather and exact barycentric interpolation of the same fitted field.

    python benchmarks/target_recovery.py                       # all meshes, default budget
    python benchmarks/target_recovery.py --both-modes --limit 4
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from common import DATA, labelled_cases, print_table  # noqa: E402


def face_part_to_vertices(F, face_mask, n):
    """A vertex is in the part when at least half of its faces are."""
    inside, total = np.zeros(n), np.zeros(n)
    np.add.at(inside, F.ravel(), np.repeat(face_mask.astype(float), 3))
    np.add.at(total, F.ravel(), 1)
    return (inside / np.maximum(total, 1) >= 0.5).astype(np.float32)


def cases():
    for data in ("human", "airplanes"):
        for name, mesh, labels, part in labelled_cases(data):
            yield name, mesh, labels == part


def fit(mesh, target, budget, iterations, resolution):
    import hl
    from hl.guidance import TargetGuidance

    config = hl.preset("paper", object="object", region="part")  # the prompt is unused by TargetGuidance
    config.optim.iterations = iterations
    config.optim.lr = 2e-3
    config.optim.field_budget = budget
    config.views.primary_view = (0.0, 0.0)
    config.render.resolution = resolution
    highlighter = hl.Highlighter(mesh, config, TargetGuidance(target), progress=False)
    result = highlighter.run()
    return highlighter, result


def pixel_difference(highlighter, result) -> float:
    """Mean |p_anchor_gather - p_exact| over covered pixels of the bank views, for the fitted field."""
    from hl.shading import anchor_values_to_pixels, vertex_values_to_pixels

    mlp = result.field.mlp
    with torch.no_grad():
        anchor_values = mlp(highlighter.anchor_points)
        vertex_values = mlp(torch.as_tensor(highlighter.V_unit, dtype=torch.float32))
        union = torch.arange(len(anchor_values))
        diffs = []
        for view in highlighter.bank.views[:64]:
            a = anchor_values_to_pixels([view], anchor_values, union, len(anchor_values))[0]
            e = vertex_values_to_pixels([view], vertex_values, highlighter.F_device)[0]
            diffs.append((a - e).abs())
    return float(torch.cat(diffs).mean())


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=1000)
    parser.add_argument("--resolution", type=int, default=224)
    parser.add_argument("--budget", type=int, default=2048)
    parser.add_argument("--both-modes", action="store_true")
    parser.add_argument("--limit", type=int, default=None, help="meshes per data set")
    args = parser.parse_args()
    if not DATA.exists():
        raise SystemExit(f"no labelled data at {DATA}")
    import logging

    import hl

    logging.getLogger("hl").setLevel(logging.ERROR)
    rows, seen = [], {}
    for name, path, face_mask in cases():
        group = name.split()[0]
        seen[group] = seen.get(group, 0) + 1
        if args.limit and seen[group] > args.limit:
            continue
        mesh = hl.load_mesh(path)
        target = face_part_to_vertices(mesh.F, face_mask, mesh.n_vertices)
        truth = target > 0.5
        start = time.perf_counter()
        h, result = fit(mesh, target, args.budget, args.iterations, args.resolution)
        row = {"mesh": name, "vertices": mesh.n_vertices, "part share": float(truth.mean()),
               "IoU": float((result.mask & truth).sum() / (result.mask | truth).sum()),
               "seconds": time.perf_counter() - start}
        if args.both_modes:
            row["pixel |anchor-exact|"] = pixel_difference(h, result) if not h.anchors.exact else 0.0
            _, exact = fit(mesh, target, None, args.iterations, args.resolution)
            row["IoU exact mode"] = float((exact.mask & truth).sum() / (exact.mask | truth).sum())
            row["IoU difference"] = abs(row["IoU"] - row["IoU exact mode"])
        rows.append(row)
        print(f"{name}: IoU {row['IoU']:.3f}", file=sys.stderr)
    mean = {k: (float(np.mean([r[k] for r in rows])) if k != "mesh" else "mean") for k in rows[0]}
    print_table(rows + [mean], f"TargetGuidance vertex IoU at p >= 0.5 ({args.iterations} iterations, lr 2e-3, "
                               f"{args.resolution} px, field budget {args.budget})")


if __name__ == "__main__":
    main()
