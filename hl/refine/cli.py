"""``hl refine``: correct a run's region by clicks given on the command line.

Imports nothing heavy at module level: ``hl --help`` builds this parser.
"""

from __future__ import annotations

import sys
from pathlib import Path

#: RefineConfig's defaults, for the help text (written here: the parser must not import numpy).
DEFAULTS = {"iterations": 0, "click_iterations": 40, "reach": 0.25, "click_lr": 2e-3, "lr": 1e-4}

DESCRIPTION = """\
Correct a run's region by clicks. Each click pulls its vertex in or out of the region, and with it
what the surface evidence gives the click: a click that lands on the wrong side of the current
region spreads through the wrong-side stretch it landed in, never across the region's boundary, no
deeper than the click itself lies from that boundary, not across creases, not past halfway to an
opposite click, and at most --reach far. Everything else is held where it was. The field is
optimised on the clicks alone (--click-iterations, about 50 ms each on a 2-core CPU: no rendering,
no CLIP), then, with --iterations N, N more iterations with the run's guidance too (a CLIP forward
and backward pass each). Every 10 iterations the whole field is checked, and the refinement ends
with the best field it saw (the source's included): it never flips more beyond the clicks' reach
than it moves where they reach. What the network cannot draw (a boundary between two neighbouring
vertices) a correction on the surface, saved with the field, settles: every clicked vertex ends on
its side. Writes a NEW run directory (default RUN-refined-1, -2, ...); RUN itself is never modified.

examples:
  hl refine runs/cow-hat --include 812,813 --exclude 40 -o runs/cow-hat-2
  hl refine runs/cow-hat --include-points "0.13,0.46,0.73;0.29,-0.1,-0.22"
  hl refine runs/cow-hat --exclude 40 --iterations 10      # and 10 iterations with the run's CLIP

Clicks are vertex ids in the mesh file's vertex order, or points in the mesh's coordinates, snapped to
the nearest vertex. Clicks recorded by an earlier refinement of RUN are kept (--forget-clicks drops them),
so `hl refine RUN` alone continues a refinement (e.g. one that was interrupted) with its clicks.
Guided iterations of a run fitted with CLIP use CLIP again (its model, prompt and precision, from
config.json); CLIP is loaded only for them. A run fitted with another guidance (TargetGuidance, whose
target is not saved) is refined with the clicks alone, with a warning: the same as --guidance none."""


def add_arguments(parser) -> None:
    parser.add_argument("run", metavar="RUN", help="a finished (or interrupted) run directory")
    parser.add_argument("--include", action="append", default=[], metavar="V1,V2,...",
                        help="vertex ids to put in the region (repeatable)")
    parser.add_argument("--exclude", action="append", default=[], metavar="V1,V2,...",
                        help="vertex ids to take out of the region (repeatable)")
    parser.add_argument("--include-points", action="append", default=[], metavar="'X,Y,Z;...'",
                        help="points in mesh coordinates to put in the region (nearest vertex)")
    parser.add_argument("--exclude-points", action="append", default=[], metavar="'X,Y,Z;...'",
                        help="points in mesh coordinates to take out of the region (nearest vertex)")
    parser.add_argument("-o", "--output", metavar="NEW_RUN", help="new run directory (default RUN-refined-N)")
    parser.add_argument("--overwrite", action="store_true", help="replace a non-empty NEW_RUN")
    parser.add_argument("--iterations", type=int, default=None, metavar="N",
                        help=f"guided iterations: the run's guidance plus the clicks (default {DEFAULTS['iterations']}; "
                             f"0 = the clicks alone)")
    parser.add_argument("--click-iterations", type=int, default=None, metavar="N",
                        help=f"click-only iterations first, without rendering or guidance "
                             f"(default {DEFAULTS['click_iterations']})")
    parser.add_argument("--guidance", default="run", choices=("run", "none"),
                        help="run: the run's own, e.g. CLIP (default); none: the clicks and the hold term "
                             "alone (fast, no CLIP)")
    parser.add_argument("--reach", type=float, default=None, metavar="R",
                        help=f"the farthest a click spreads along the surface, share of the bounding-box diagonal "
                             f"(default {DEFAULTS['reach']:g}; 0 = the clicked vertices only)")
    parser.add_argument("--strength", type=float, default=None, metavar="S",
                        help="weight of the click term against the guidance (default 1)")
    parser.add_argument("--hold", type=float, default=None, metavar="H",
                        help="weight of the term that keeps the field where it was away from the clicks "
                             "(default 1; 0 = none)")
    parser.add_argument("--click-lr", type=float, default=None,
                        help=f"Adam learning rate of the click-only iterations (default {DEFAULTS['click_lr']:g})")
    parser.add_argument("--lr", type=float, default=None,
                        help=f"Adam learning rate of the guided iterations (default {DEFAULTS['lr']:g})")
    parser.add_argument("--seed", type=int, default=None, help="view sampling seed (default: the run's)")
    parser.add_argument("--device", default=None, help="auto, cpu, cuda or cuda:N (default: the run's setting)")
    parser.add_argument("--forget-clicks", action="store_true",
                        help="drop the clicks recorded by earlier refinements of RUN")
    from ..cli_options import add_progress_options

    add_progress_options(parser)


def parse_vertex_ids(texts: list[str], option: str) -> list[int]:
    """['1,2', '7'] -> [1, 2, 7]; one-line error for anything else."""
    from ..errors import InputError

    ids = []
    for text in texts:
        for token in text.replace(" ", ",").split(","):
            if not token:
                continue
            try:
                ids.append(int(token))
            except ValueError:
                raise InputError(f"{option} '{text}': expected vertex ids separated by commas, "
                                 f"e.g. 12,40,511") from None
    return ids


def parse_points(texts: list[str], option: str):
    """['x,y,z;x,y,z'] -> (k, 3) float64; one-line error for anything else."""
    import numpy as np

    from ..errors import InputError

    points = []
    for text in texts:
        for chunk in text.split(";"):
            if not chunk.strip():
                continue
            try:
                xyz = [float(v) for v in chunk.split(",")]
            except ValueError:
                xyz = []
            if len(xyz) != 3 or not all(np.isfinite(xyz)):
                raise InputError(f"{option} '{text}': expected points as X,Y,Z separated by ';', "
                                 f"e.g. '0.1,0.5,0;0.2,0.4,0'")
            points.append(xyz)
    return np.array(points, dtype=np.float64).reshape(-1, 3)


def run(args) -> int:
    from ..cli_common import EXIT_INTERRUPTED
    from ..cli_options import progress_from_args
    from ..errors import InputError
    from ..highlighter import Interrupted
    from .refiner import refine, refined_run_dir

    include = parse_vertex_ids(args.include, "--include")
    exclude = parse_vertex_ids(args.exclude, "--exclude")
    include_points = parse_points(args.include_points, "--include-points")
    exclude_points = parse_points(args.exclude_points, "--exclude-points")
    if not Path(args.run).is_dir():
        what = "is a file, not a run directory (make one with hl highlight)" if Path(args.run).exists() \
            else "no such run directory"
        raise InputError(f"{args.run}: {what}")
    out = Path(args.output) if args.output else refined_run_dir(args.run)
    options = {name: getattr(args, name) for name in ("iterations", "click_iterations", "reach", "strength", "hold",
                                                      "click_lr", "lr", "seed", "device")
               if getattr(args, name) is not None}
    try:
        result = refine(args.run, include, exclude, include_points=include_points, exclude_points=exclude_points,
                        guidance=args.guidance, run_dir=out, overwrite=args.overwrite,
                        progress=progress_from_args(args), keep_clicks=not args.forget_clicks, **options)
    except Interrupted as stopped:
        print(f"hl: interrupted after iteration {stopped.result.iterations_done}; the refinement so far is in "
              f"{out}; refine again from {args.run} or from {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    clicks = result.field.meta["clicks"]
    p, threshold = result.probabilities, result.config.threshold
    obeyed = int((p[clicks["include"]] >= threshold).sum() + (p[clicks["exclude"]] < threshold).sum())
    total = len(clicks["include"]) + len(clicks["exclude"])
    print(f"{out}: {int(result.mask.sum())} of {len(p)} vertices highlighted ({result.mask.mean():.1%}); "
          f"{obeyed} of {total} clicks obeyed; see {out / 'renders' / 'final.png'}")
    return 0
