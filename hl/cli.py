"""The ``hl`` command: ``hl highlight`` and ``hl render``."""

from __future__ import annotations

import argparse
import sys
from importlib import import_module
from pathlib import Path

PROG = "hl"


def _example_mesh(name: str) -> Path:
    """A mesh shipped with the pymeshlab wheel (cow, bunny, airplane, ...)."""
    from .example_meshes import example_mesh

    return example_mesh(name, what=f"--example {name}")


def build_parser() -> argparse.ArgumentParser:
    from .cli_common import ArgumentParser, add_version_option
    from .cli_options import add_highlight_options

    parser = ArgumentParser(prog=PROG, description="Localise regions on 3D meshes from text (3D Highlighter).")
    add_version_option(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    h = sub.add_parser("highlight", help="optimise a highlight field for a text prompt",
                       description="Optimise a neural field so that CLIP sees 'a gray OBJECT with highlighted "
                                   "REGION'; writes a run directory.")
    h.add_argument("mesh", nargs="?", help="input mesh (obj, off, ply, stl, glb)")
    h.add_argument("--example", metavar="NAME", help="use a sample mesh shipped with pymeshlab (e.g. cow)")
    h.add_argument("--object", help="what the mesh is, e.g. dog")
    h.add_argument("--region", help="what to highlight, e.g. hat")
    h.add_argument("-o", "--output", metavar="RUN_DIR", help="run directory (default runs/<mesh>-<region>)")
    h.add_argument("--overwrite", action="store_true", help="replace a non-empty run directory")
    h.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run")
    add_highlight_options(h)

    r = sub.add_parser("render", help="render a mesh (optionally with probabilities) to a PNG")
    r.add_argument("mesh", nargs="?")
    r.add_argument("--example", metavar="NAME")
    r.add_argument("--probabilities", metavar="FILE", help=".npy of per-vertex probabilities")
    r.add_argument("--run", metavar="RUN_DIR", help="take the probabilities of a highlight run")
    r.add_argument("-o", "--output", required=True, metavar="PNG")
    r.add_argument("--views", type=int, default=4, help="number of views (default 4)")
    r.add_argument("--resolution", type=int, default=384)
    r.add_argument("--up", default="y", help="axis that points up (default y)")

    for name, (module, summary) in SUBCOMMANDS.items():
        command = import_module(module)
        p = sub.add_parser(name, help=summary, description=getattr(command, "DESCRIPTION", summary),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        command.add_arguments(p)
    return parser


#: Subcommands that live in their own subpackage: name -> (module, one-line help).
#: Each module defines ``add_arguments(parser)`` and ``run(args) -> int`` and must
#: import nothing heavy at module level (``hl --help`` imports it).
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "refine": ("hl.refine.cli", "correct a run's region by clicks (vertex ids or points); writes a new run"),
    "view": ("hl.viewer.cli", "look at runs, segmentations and edits in the browser; refine by clicks"),
    "batch": ("hl.batch.cli", "run many meshes and prompts from a JOBS file, on local workers or a Ray cluster"),
    "stylize": ("hl.stylize.cli", "colours and geometric detail from text (Text2Mesh), whole mesh or in a region"),
    "blender-addon": ("hl.blender.cli", "write the Blender add-on as an installable zip (runs this hl)"),
}


#: Options that ``--resume`` takes from the run itself (the run's config.json and run.json).
_FIXED_BY_RUN = ("mesh", "example", "object", "region", "output", "overwrite", "preset", "clip", "views", "lr",
                 "seed", "device", "precision", "threads", "up", "primary_view", "field_budget", "bank_size",
                 "checkpoint_every")


def _highlight(args) -> int:
    from .cli_common import EXIT_INTERRUPTED
    from .cli_options import config_from_args, progress_from_args
    from .errors import InputError
    from .highlighter import Interrupted, highlight, resume
    from .mesh import load_mesh
    from .run_dir import prepare_run_dir

    progress = progress_from_args(args)
    try:
        if args.resume:
            given = [name for name in _FIXED_BY_RUN if getattr(args, name) not in (None, False, "paper")]
            if given:
                options = ", ".join("MESH" if n == "mesh" else "--" + n.replace("_", "-") for n in given)
                raise InputError(f"--resume continues a run with its own mesh, prompt and settings; "
                                 f"drop {options} (only --iterations and --progress apply)")
            result = resume(args.resume, progress=progress, iterations=args.iterations)
            run_dir = Path(args.resume)
        else:
            if bool(args.mesh) == bool(args.example):
                raise InputError("give a mesh file or --example NAME (exactly one)")
            mesh_path = Path(args.mesh) if args.mesh else _example_mesh(args.example)
            if not args.object or not args.region:
                raise InputError("--object and --region are required, e.g. --object dog --region hat")
            config = config_from_args(args, args.object, args.region).validate()
            if args.output:
                run_dir = Path(args.output)
            else:
                run_dir = Path("runs") / f"{mesh_path.stem}-{args.region.replace(' ', '_').replace('/', '_')}"
            # missing folders of -o (runs/ on a fresh checkout) are made by highlight() once mesh and CLIP load
            prepare_run_dir(run_dir, overwrite=args.overwrite, create=False)
            mesh = load_mesh(mesh_path)  # a bad mesh stops here, before anything is written
            result = highlight(mesh, config=config, run_dir=run_dir, progress=progress, overwrite=args.overwrite)
    except Interrupted as stopped:
        where = stopped.checkpoint.parent if stopped.checkpoint is not None else None
        print(f"{PROG}: interrupted after iteration {stopped.result.iterations_done}; outputs so far and a "
              f"resumable checkpoint are in {where}; continue with: hl highlight --resume {where}",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    share = float(result.mask.mean())
    print(f"{run_dir}: {result.mask.sum()} of {len(result.mask)} vertices highlighted ({share:.1%}); "
          f"see {run_dir / 'renders' / 'final.png'}")
    return 0


def _render(args) -> int:
    from .errors import InputError
    from .highlighted_mesh import highlight_colors
    from .mesh import load_mesh
    from .normalize import UP_AXES
    from .probabilities import load_probabilities
    from .render import render_grid, save_png
    from .atomic import check_output_dir, make_dirs

    if bool(args.mesh) == bool(args.example):
        raise InputError("give a mesh file or --example NAME (exactly one)")
    if args.probabilities and args.run:
        raise InputError("give --probabilities or --run, not both")
    if not (1 <= args.views <= 64 and 16 <= args.resolution <= 4096):
        raise InputError("--views must lie in [1, 64] and --resolution in [16, 4096]")
    if args.up not in UP_AXES:
        raise InputError(f"unknown up axis '{args.up}' (choose from {', '.join(UP_AXES)})")
    out = Path(args.output)
    if out.suffix.lower() != ".png":
        raise InputError(f"{out}: output must be a .png file")
    if out.is_dir():
        raise InputError(f"{out}: is a directory, expected a .png file name")
    check_output_dir(out.parent)  # missing folders are made only once the inputs loaded
    mesh_path = Path(args.mesh) if args.mesh else _example_mesh(args.example)
    mesh = load_mesh(mesh_path)
    colors = None
    if args.probabilities or args.run:
        source = Path(args.probabilities) if args.probabilities else Path(args.run) / "probabilities.npy"
        if args.run and not Path(args.run).is_dir():
            raise InputError(f"{args.run}: no such run directory")
        colors = highlight_colors(load_probabilities(source, mesh.n_vertices))
    image = render_grid(mesh.V, mesh.F, vertex_colors=colors, n_views=args.views, resolution=args.resolution,
                        up=args.up, columns=min(args.views, 4))
    make_dirs(out.parent)
    save_png(out, image)
    print(f"wrote {out}")
    return 0


def _main(argv) -> int:
    args = build_parser().parse_args(argv)
    if args.command in SUBCOMMANDS:
        return import_module(SUBCOMMANDS[args.command][0]).run(args)
    return {"highlight": _highlight, "render": _render}[args.command](args)


def main(argv=None) -> int:
    """Console entry point of ``hl``."""
    from .cli_common import run_cli

    return run_cli(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
