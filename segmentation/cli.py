"""``hl-segment``: several regions -> one label per face, by graph cut.

::

    hl-segment person.obj --object person --regions head torso arms legs -o seg/
    hl-segment person.obj --probabilities head.npy torso.npy --names head torso -o seg/
    hl-segment person.obj --runs seg/runs/head seg/runs/torso -o seg2/ --smoothness 0.1

The first form runs the highlighter once per region (``--jobs N`` runs N at
a time in separate processes) and keeps each run in ``OUT_DIR/runs/<name>/``;
the other two reuse probabilities that already exist and optimise nothing.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Sequence

from hl.errors import InputError

log = logging.getLogger("segmentation")
PROG = "hl-segment"


def build_parser() -> argparse.ArgumentParser:
    from hl.cli_common import add_version_option
    from hl.cli_options import add_highlight_options

    from .graph import CONVEX_WEIGHT
    from .multilevel import PLAIN_BELOW
    from .segment import SMOOTHNESS, SOLVERS

    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Segment a mesh into named parts: localise each class (or load its probabilities), then "
                    "smooth the labels with a multi-label graph cut whose boundaries prefer concave creases.",
        epilog="Outputs in OUT_DIR: labels.npy (int64 per face), vertex_labels.npy, labels.json (id -> name, "
               "area shares, energies), segmentation.ply (face colours), parts/<name>.ply, "
               "renders/segmentation.png; with --regions also runs/<name>/ (reuse with --runs).")
    add_version_option(parser)
    parser.add_argument("mesh", metavar="MESH", help="input mesh (OBJ, OFF, PLY, STL, GLB)")
    source = parser.add_argument_group("class probabilities (one of)")
    one = source.add_mutually_exclusive_group(required=True)
    one.add_argument("--regions", nargs="+", metavar="REGION",
                     help="highlight each region with the highlighter (needs --object)")
    one.add_argument("--probabilities", nargs="+", metavar="NPY",
                     help="per-vertex probability files (.npy, float in [0, 1]), one per class")
    one.add_argument("--runs", nargs="+", metavar="RUN_DIR", help="finished highlight run directories, one per class")
    source.add_argument("--object", metavar="NAME", help="the object, for the prompt (with --regions)")
    source.add_argument("--names", nargs="+", metavar="NAME",
                        help="class names (default: the regions, the .npy file names, or each run's region)")
    parser.add_argument("-o", "--out", metavar="OUT_DIR", default=None,
                        help="output folder, created with its missing parents (default: ./<mesh name>_segmentation)")
    cut = parser.add_argument_group("graph cut")
    cut.add_argument("--smoothness", "--lambda", type=float, default=SMOOTHNESS, metavar="λ",
                     help=f"weight of the boundary term; 0 = per-face argmax (default {SMOOTHNESS:g})")
    cut.add_argument("--none-label", action="store_true",
                     help="add a 'none' class for faces that no class claims (p < 0.5 for all)")
    cut.add_argument("--min-part", type=float, default=0.0, metavar="FRACTION",
                     help="merge connected parts smaller than this share of the surface area into their "
                          "best neighbour, e.g. 0.005 (default 0: off)")
    cut.add_argument("--solver", choices=SOLVERS, default="auto",
                     help="alpha-expansion on the whole graph ('plain', the reference) or coarse-to-fine "
                          "('multilevel', within 0.15%% of plain's energy on the benchmark's hard maps, many times faster on large meshes); "
                          f"default 'auto': multilevel above {PLAIN_BELOW} faces")
    cut.add_argument("--convex-weight", type=float, default=CONVEX_WEIGHT, metavar="W",
                     help=f"how strongly convex creases attract cuts relative to concave ones (default {CONVEX_WEIGHT:g})")
    run = parser.add_argument_group("runs")
    run.add_argument("--jobs", type=int, default=1, metavar="N",
                     help="highlight N classes at a time, in separate processes (default 1)")
    run.add_argument("--overwrite", action="store_true", help="write into a non-empty OUT_DIR, replacing its outputs and run directories")
    run.add_argument("--no-render", action="store_true", help="skip renders/segmentation.png")
    add_highlight_options(parser)
    return parser


def _default_names_from_files(paths) -> list:
    names = []
    for p in paths:
        name = Path(p).name
        for suffix in (".probabilities.npy", ".npy"):
            if name.endswith(suffix):
                name = name[: -len(suffix)]
                break
        names.append(name)
    return names


def _run_up_axis(run_dir) -> str | None:
    """The up axis a run was made with (its config.json), for the render."""
    try:
        return json.loads((Path(run_dir) / "config.json").read_text()).get("up")
    except (OSError, ValueError, AttributeError):
        return None


def _load_runs(run_dirs, mesh) -> tuple[list, list]:
    import numpy as np

    from hl.run_dir import load_run

    maps, names = [], []
    for d in run_dirs:
        hm = load_run(d)
        if len(hm.V) != mesh.n_vertices or len(hm.F) != mesh.n_faces or not np.array_equal(hm.F, mesh.F):
            raise InputError(f"{d}: this run was made on a different mesh "
                             f"({len(hm.V)} vertices, {len(hm.F)} faces; {mesh.source} has "
                             f"{mesh.n_vertices} and {mesh.n_faces})")
        if not np.allclose(hm.V, mesh.V, rtol=0, atol=1e-6 * max(float(np.ptp(mesh.V, axis=0).max()), 1e-12)):
            raise InputError(f"{d}: this run was made on a mesh with other vertex positions than {mesh.source}")
        maps.append(hm.p)
        region = (hm.field.meta or {}).get("region") if hm.field is not None else None
        names.append(str(region) if region else Path(d).resolve().name)
    return maps, names


def _print_table(seg, out_dir: Path, stream=None) -> None:
    stream = stream if stream is not None else sys.stdout
    share = seg.area_share()
    import numpy as np

    counts = np.bincount(seg.labels, minlength=seg.n_classes)
    width = max(5, max(len(n) for n in seg.names))
    print(seg.summary(), file=stream)
    print(f"{'id':>3}  {'class':<{width}}  {'faces':>8}  {'area':>6}", file=stream)
    for k, name in enumerate(seg.names):
        print(f"{k:>3}  {name:<{width}}  {counts[k]:>8}  {100 * share[k]:>5.1f}%", file=stream)
    print(f"wrote {out_dir}/", file=stream)


def _body(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)

    from hl.mesh import load_mesh
    from hl.probabilities import load_probabilities

    from .segment import check_names, segment

    if args.smoothness < 0 or args.smoothness != args.smoothness:
        raise InputError(f"--smoothness must be >= 0, got {args.smoothness}")
    if not 0 <= args.min_part < 1:
        raise InputError(f"--min-part must lie in [0, 1), got {args.min_part}")
    if args.convex_weight < 0:
        raise InputError(f"--convex-weight must be >= 0, got {args.convex_weight}")
    if args.jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {args.jobs}")
    if args.regions and not args.object:
        raise InputError("--regions needs --object (it fills the prompt: "
                         "'A 3D render of a gray {object} with highlighted {region}')")
    if args.object and not args.regions:
        log.warning("--object is only used with --regions; ignored")

    mesh = load_mesh(args.mesh)
    out_dir = Path(args.out) if args.out else Path(f"{Path(args.mesh).stem}_segmentation")
    from hl.atomic import check_output_dir

    check_output_dir(out_dir)  # before any work, and without writing anything
    if out_dir.is_dir() and any(out_dir.iterdir()) and not args.overwrite:
        reuse = f", or reuse its highlights with --runs {out_dir}/runs/*" if (out_dir / "runs").is_dir() else ""
        raise InputError(f"{out_dir}: output folder is not empty (pass --overwrite to replace its contents{reuse})")

    sources = {}
    if args.regions:
        names = args.names if args.names else list(args.regions)
        names = check_names(names, len(args.regions), args.none_label)
        from hl.cli_options import config_from_args, progress_from_args

        from .regions import highlight_classes

        config = config_from_args(args, object=args.object)
        from hl.atomic import make_dirs, remove_empty_dirs

        created = make_dirs(out_dir)
        try:
            P, dirs = highlight_classes(mesh, args.object, args.regions, config, names=names, jobs=args.jobs,
                                        run_root=out_dir / "runs", progress=progress_from_args(args),
                                        overwrite=args.overwrite)
        except InputError:  # a bad option (e.g. unreachable CLIP weights) leaves no new folder behind
            remove_empty_dirs(created)
            raise
        maps = P
        sources = {n: str(d) for n, d in zip(names, dirs)}
    elif args.probabilities:
        default = _default_names_from_files(args.probabilities)
        names = check_names(args.names if args.names else default, len(args.probabilities), args.none_label)
        maps = [load_probabilities(p, mesh.n_vertices) for p in args.probabilities]
        sources = {n: str(Path(p).resolve()) for n, p in zip(names, args.probabilities)}
    else:
        maps, default = _load_runs(args.runs, mesh)
        names = check_names(args.names if args.names else default, len(args.runs), args.none_label)
        sources = {n: str(Path(d).resolve()) for n, d in zip(names, args.runs)}
        if args.up is None:
            args.up = _run_up_axis(args.runs[0])

    seg = segment(mesh.V, mesh.F, maps, names=names, smoothness=args.smoothness, none_label=args.none_label,
                  min_part=args.min_part, convex_weight=args.convex_weight, solver=args.solver)
    from .export import export_segmentation

    export_segmentation(seg, out_dir, render=not args.no_render, up=args.up or "y", sources=sources,
                        mesh_path=mesh.source)
    _print_table(seg, out_dir)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``hl-segment``."""
    from hl.cli_common import run_cli

    return run_cli(PROG, _body, argv)


if __name__ == "__main__":
    sys.exit(main())
