"""``hl stylize``: colours and geometric detail from text (Text2Mesh's method), whole mesh or in a region.

Imports nothing heavy at module level: ``hl --help`` imports this module.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

DESCRIPTION = """\
Optimise a neural style field (colour + displacement along the normal, Text2Mesh's method) so that
CLIP sees PROMPT in renders of the displaced, coloured mesh; writes a run directory with styled.ply
(the input's vertices moved, its faces, vertex colours: what hl-edit style/compose take), colors.npy,
displacement.npy and the field (style_field.safetensors + .json).

  hl stylize shoe.obj --prompt "a shoe made of cactus" -o runs/shoe-cactus
  hl stylize dog.obj --prompt "a dog made of bricks" --within runs/dog-hat          # only in the region
  hl stylize dog.obj --prompt "a hat made of bricks" --object dog --region hat      # highlight first
  hl stylize --resume runs/shoe-cactus
"""

#: Options that ``--resume`` takes from the run itself.
FIXED_BY_RUN = ("mesh", "example", "prompt", "output", "overwrite", "within", "within_probabilities", "object",
                "region", "threshold", "formats", "highlight_iterations", "preset", "clip", "views", "lr", "seed",
                "device", "precision", "threads", "up", "primary_view", "field_budget", "raster_every",
                "checkpoint_every")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..cli_options import add_progress_options
    from .config import AUTO_RASTER_FACES

    p.add_argument("mesh", nargs="?", help="input mesh (obj, off, ply, stl, glb)")
    p.add_argument("--example", metavar="NAME", help="use a sample mesh shipped with pymeshlab (e.g. cow)")
    p.add_argument("--prompt", help="the style, e.g. 'a shoe made of cactus' (CLIP's text as it is)")
    p.add_argument("-o", "--output", metavar="RUN_DIR", help="run directory (default runs/<mesh>-<prompt>)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty run directory")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run")
    p.add_argument("--format", dest="formats", nargs="+", metavar="FMT", default=None,
                   help="also write styled.glb and/or styled.obj (styled.ply is always written)")
    w = p.add_argument_group("localised stylization (at most one source of the region)")
    w.add_argument("--within", metavar="RUN", help="only inside the region of this highlight run of the same mesh")
    w.add_argument("--within-probabilities", metavar="FILE", help="only inside the region of these per-vertex p (.npy)")
    w.add_argument("--object", help="with --region: run the highlighter first (into RUN_DIR/highlight)")
    w.add_argument("--region", help="the region to highlight first, e.g. hat")
    w.add_argument("--threshold", type=float, default=None, metavar="T",
                   help="blend by the mask p >= T (default: blend by p itself)")
    w.add_argument("--highlight-iterations", type=int, default=None, metavar="N",
                   help="iterations of that highlight (default: its paper preset's 2500)")
    g = p.add_argument_group("stylizer options")
    g.add_argument("--preset", default="paper", choices=("fast", "paper"),
                   help="paper = Text2Mesh's settings (1500 iterations, 45 CLIP images each); fast = 500 iterations, "
                        "25 CLIP images each")
    g.add_argument("--clip", default=None, metavar="SPEC",
                   help="CLIP model: ARCH:PRETRAINED (e.g. ViT-B-32:openai), ARCH:/path/to/checkpoint, ARCH:random "
                        "(testing only) or auto (as hl highlight)")
    g.add_argument("--iterations", type=int, default=None, metavar="N", help="optimisation steps (paper: 1500)")
    g.add_argument("--views", type=int, default=None, metavar="N", help="views per iteration (paper: 5)")
    g.add_argument("--lr", type=float, default=None, help="Adam learning rate at the start (paper: 5e-4)")
    g.add_argument("--seed", type=int, default=None, help="random seed (default 0); same seed, same result on CPU")
    g.add_argument("--device", default=None, help="auto, cpu, cuda or cuda:N (default auto)")
    g.add_argument("--precision", default=None, choices=("auto", "fp32", "bf16", "fp16"),
                   help="arithmetic of CLIP's image encoder (default auto, as hl highlight); the field, rendering, "
                        "loss and optimiser stay fp32")
    g.add_argument("--threads", type=int, default=None, metavar="N", help="torch CPU threads (recorded)")
    g.add_argument("--up", default=None, choices=("x", "y", "z", "-x", "-y", "-z"),
                   help="axis of the mesh that points up (default y)")
    g.add_argument("--primary-view", default=None, metavar="AZIM,ELEV",
                   help="primary view in degrees (default: the best of a 360-degree ring, scored by CLIP)")
    g.add_argument("--field-budget", default=None, metavar="N|exact",
                   help="field evaluations per iteration (default 4096 anchors; 'exact' = every vertex)")
    g.add_argument("--raster-every", type=int, default=None, metavar="N",
                   help="rebuild the ray-casting scene of the displaced mesh every N iterations (default: "
                        f"every iteration below {AUTO_RASTER_FACES // 1000}k faces, every 4 from there)")
    g.add_argument("--checkpoint-every", type=int, default=None, metavar="N",
                   help="write a resumable checkpoint every N iterations (default 100)")
    add_progress_options(g)


def config_from_args(args):
    """The :class:`~hl.stylize.config.StyleConfig` the parsed options describe."""
    from ..cli_options import parse_field_budget, parse_primary_view
    from .config import style_preset

    config = style_preset(args.preset)
    config.prompt = args.prompt or ""
    for option, (section, name) in {"clip": (None, "clip"), "device": (None, "device"),
                                    "precision": (None, "precision"), "threads": (None, "threads"),
                                    "up": (None, "up"), "iterations": ("optim", "iterations"),
                                    "lr": ("optim", "lr"), "seed": ("optim", "seed"),
                                    "checkpoint_every": ("optim", "checkpoint_every"),
                                    "views": ("views", "n_views"), "raster_every": ("render", "raster_every")
                                    }.items():
        value = getattr(args, option)
        if value is not None:
            setattr(config if section is None else getattr(config, section), name, value)
    if args.primary_view is not None:
        config.views.primary_view = parse_primary_view(args.primary_view)
    if args.field_budget is not None:
        config.optim.field_budget = parse_field_budget(args.field_budget)
    if args.threshold is not None:
        config.within.mode, config.within.threshold = "mask", args.threshold
    return config


def _slug(text: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9._-]+", "_", text.strip())[:60].strip("_") or "style"


def run(args) -> int:
    from ..cli import PROG, _example_mesh
    from ..cli_common import EXIT_INTERRUPTED
    from ..cli_options import progress_from_args
    from ..errors import InputError
    from ..loop import Interrupted
    from ..mesh import load_mesh
    from . import outputs
    from .stylizer import resume, stylize
    from .within import resolve_within

    progress = progress_from_args(args)
    run_dir = None
    try:
        if args.resume:
            given = [n for n in FIXED_BY_RUN if getattr(args, n, None) not in (None, False, "paper")]
            if given:
                options = ", ".join("MESH" if n == "mesh" else "--" + ("format" if n == "formats" else
                                                                        n.replace("_", "-")) for n in given)
                raise InputError(f"--resume continues a run with its own mesh, prompt, region and settings; "
                                 f"drop {options} (only --iterations and --progress apply)")
            run_dir = Path(args.resume)
            result = resume(run_dir, progress=progress, iterations=args.iterations)
        else:
            if bool(args.mesh) == bool(args.example):
                raise InputError("give a mesh file or --example NAME (exactly one)")
            if not args.prompt or not args.prompt.strip():
                raise InputError("--prompt is empty; say what the style is, e.g. --prompt 'a shoe made of cactus'")
            sources = [n for n in ("within", "within_probabilities") if getattr(args, n)]
            if args.object or args.region:
                if not (args.object and args.region):
                    raise InputError("--object and --region go together (the highlight to stylize inside)")
                sources.append("object")
            if len(sources) > 1:
                raise InputError("give at most one of --within, --within-probabilities, --object/--region")
            if args.threshold is not None and not sources:
                raise InputError("--threshold sets the mask of a region; give --within, --within-probabilities "
                                 "or --object/--region too")
            if args.highlight_iterations is not None and "object" not in sources:
                raise InputError("--highlight-iterations goes with --object/--region")
            config = config_from_args(args).validate()
            formats = outputs.check_formats(args.formats)
            mesh_path = Path(args.mesh) if args.mesh else _example_mesh(args.example)
            run_dir = Path(args.output) if args.output else Path("runs") / f"{mesh_path.stem}-{_slug(args.prompt)}"
            outputs.prepare(run_dir, overwrite=args.overwrite, create=False)
            mesh = load_mesh(mesh_path)  # a bad mesh stops here, before anything is written
            within, record = args.within or args.within_probabilities, {}
            if within is not None:
                resolve_within(within, mesh)  # a foreign run or bad p stops here, before anything is written
            if "object" in sources:
                within = _highlight_first(args, mesh, run_dir, config, progress)
                record = {"within_run": str(run_dir / "highlight")}
                config.within.source = f"highlight of '{args.region}' on '{args.object}' ({run_dir / 'highlight'})"
            result = stylize(mesh, within=within, config=config, run_dir=run_dir, progress=progress,
                             overwrite=args.overwrite or "object" in sources, extra_formats=formats, record=record)
    except Interrupted as stopped:
        where = stopped.checkpoint.parent if stopped.checkpoint is not None else run_dir
        if stopped.checkpoint is not None and stopped.checkpoint.parent.name == "highlight" and \
                not (stopped.checkpoint.parent.parent / "run.json").is_file():
            print(f"{PROG}: interrupted while highlighting the region; continue with: hl highlight --resume {where}, "
                  f"then hl stylize ... --within {where}", file=sys.stderr)
            return EXIT_INTERRUPTED
        print(f"{PROG}: interrupted after iteration {stopped.result.iterations_done}; outputs so far and a "
              f"resumable checkpoint are in {where}; continue with: hl stylize --resume {where}", file=sys.stderr)
        return EXIT_INTERRUPTED
    d = result.displacement
    diag = float(math.dist(result.mesh.V.min(axis=0), result.mesh.V.max(axis=0)))
    print(f"{run_dir}: styled.ply, colors.npy, displacement.npy (up to {abs(d).max() / diag if diag else 0:.1%} of "
          f"the diagonal); see {run_dir / 'renders' / 'final.png'}")
    return 0


def _highlight_first(args, mesh, run_dir: Path, config, progress):
    """Highlight ``--region`` on ``--object`` into RUN_DIR/highlight with the run's CLIP, seed and device."""
    from ..config import preset
    from ..highlighter import highlight

    h = preset("paper", object=args.object, region=args.region, clip=config.clip, device=config.device,
               precision=config.precision, threads=config.threads, up=config.up)
    h.optim.seed = config.optim.seed
    if args.highlight_iterations is not None:
        h.optim.iterations = args.highlight_iterations
    h.validate()
    out = run_dir / "highlight"
    return highlight(mesh, config=h, run_dir=out, progress=progress, overwrite=True)
