"""What a first click claims, against the truth, before any optimisation.

On the cases of ``bench_clicks.py`` (the same meshes, wrong starts and click
protocols; the fitted wrong starts from its ``--cache``, fitted here when
missing) the first click's spread (``hl.refine.neighbourhood.click_targets``,
the default reach) is compared with the true part. Per protocol and start,
summed over the meshes, of the vertices the click would change:

``decided``  those it decides (weight 1, no deeper than the click: the surface
             correction settles them), as right / wrong: whether the truth
             has them on the click's side;
``fade``     the rest it reaches, each counted with its weight, right / wrong.

One column per spread setting, ``SPREAD:DEPTH_SLACK`` (``--settings``): the
reach along the surface in times the click's depth, and how much deeper than
the click the weight reaches 0. No refinement runs, so a setting costs
seconds; what the network then makes of a claim, ``bench_clicks.py`` measures.

    python benchmarks/bench_click_claims.py --cache fits/ --settings 3:1.5 4:1.25
    python benchmarks/bench_click_claims.py --cache fits/ --data airplanes --limit 2 --protocol boundary
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_clicks import PROTOCOLS, STARTS, fit_cache, fit_wrong_start, set_spread, wrong_start  # noqa: E402
from common import DATA, labelled_cases, print_table  # noqa: E402
from target_recovery import face_part_to_vertices  # noqa: E402


def claim_counts(targets, mask: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(4,) float: decided right, decided wrong, fade right, fade wrong (weighted), of what the click would change.

    Parameters
    ----------
    targets : hl.refine.neighbourhood.ClickTargets
        One click's spread.
    mask, truth : (n,) bool
        The prediction the click corrects, and the true part.
    """
    label = targets.targets > 0.5
    changes = mask[targets.vertices] != label
    right = truth[targets.vertices] == label
    decided, fade = targets.decided & changes, ~targets.decided & changes
    return np.array([(decided & right).sum(), (decided & ~right).sum(),
                     (targets.weights * (fade & right)).sum(), (targets.weights * (fade & ~right)).sum()], float)


def parse_setting(text: str) -> tuple[float, float]:
    try:
        spread, slack = (float(x) for x in text.split(":"))
    except ValueError:
        raise SystemExit(f"--settings {text!r}: expected SPREAD:DEPTH_SLACK, e.g. 3:1.5") from None
    return spread, slack


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", choices=("human", "airplanes", "both"), default="both")
    parser.add_argument("--limit", type=int, default=None, help="meshes per data set (default: 3 humans, 2 airplanes)")
    parser.add_argument("--skip", type=int, default=0, help="skip this many meshes first")
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS) + ["both"], default="both")
    parser.add_argument("--settings", nargs="+", default=["3:1.5", "4:1.25"], metavar="SPREAD:DEPTH_SLACK")
    parser.add_argument("--cache", type=Path, required=True, metavar="DIR",
                        help="bench_clicks.py's --cache: the fitted wrong starts (fitted and kept there when missing)")
    parser.add_argument("--fit-iterations", type=int, default=300)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads of the fits (part of the cache key)")
    args = parser.parse_args()
    settings = [parse_setting(s) for s in args.settings]
    if not DATA.exists():
        raise SystemExit(f"no labelled data at {DATA}")
    import hl
    from hl.refine.neighbourhood import click_targets
    from hl.refine.refiner import RefineConfig
    from hl.refine.surface import surface_graph

    logging.getLogger("hl").setLevel(logging.ERROR)
    reach = RefineConfig().reach
    protocols = sorted(PROTOCOLS) if args.protocol == "both" else [args.protocol]
    totals: dict[tuple, np.ndarray] = {}
    for data in (("human", "airplanes") if args.data == "both" else (args.data,)):
        limit = args.limit if args.limit is not None else {"human": 3, "airplanes": 2}[data]
        for name, path, labels, part in list(labelled_cases(data))[args.skip:args.skip + limit]:
            mesh = hl.load_mesh(path)
            truth = face_part_to_vertices(mesh.F, labels == part, mesh.n_vertices) > 0.5
            surface = surface_graph(mesh.V, mesh.F)
            for start in STARTS:
                wrong = wrong_start(mesh.V, mesh.F, labels, part, truth, start)
                fit, _ = fit_wrong_start(mesh, wrong, args.fit_iterations, args.threads,
                                         fit_cache(args.cache, data, start, path, args.fit_iterations, args.threads))
                for protocol in protocols:
                    vertex, inside = PROTOCOLS[protocol](mesh.V, mesh.F, fit.mask, truth)
                    include = np.array([vertex] if inside else [], np.int64)
                    exclude = np.array([] if inside else [vertex], np.int64)
                    for setting in settings:
                        set_spread(*setting)
                        targets = click_targets(surface, include, exclude, fit.mask, reach)
                        key = (protocol, data, start, setting)
                        totals[key] = totals.get(key, 0) + claim_counts(targets, fit.mask, truth)
            print(f"{name}: done", file=sys.stderr, flush=True)
    rows = []
    for protocol, data, start in sorted({key[:3] for key in totals}):
        row = {"protocol": protocol, "data": data, "start": start}
        for setting in settings:
            d_right, d_wrong, f_right, f_wrong = totals[(protocol, data, start, setting)]
            row[f"{setting[0]:g}:{setting[1]:g} decided"] = f"{d_right:.0f} / {d_wrong:.0f}"
            row[f"{setting[0]:g}:{setting[1]:g} fade"] = f"{f_right:.0f} / {f_wrong:.0f}"
        rows.append(row)
    print_table(rows, "What the first click would change, right / wrong against the truth "
                      "(summed over the meshes; fade weighted by the click's weight)")


if __name__ == "__main__":
    main()
