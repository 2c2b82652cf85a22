"""``hl-edit``: apply editing operations to a mesh with a region.

Syntax::

    hl-edit OP [MESH] [OP options] [then OP [OP options]]... REGION -o OUT
    hl-edit --pipeline STEPS.txt [MESH] REGION -o OUT
    hl-edit --list
    hl-edit OP --help

``then`` separates operations, applied left to right; a pipeline file holds
the same steps one per line (``#`` comments). The common options (MESH, the
region source, ``-o`` and the highlighter's options) may appear in any step.
"""

from __future__ import annotations

import argparse
import logging
import shlex
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from hl.cli_common import add_version_option
from hl.errors import InputError

from .plugin import EditPlugin, discover, get_plugin

PROG = "hl-edit"
SEPARATOR = "then"
log = logging.getLogger("edits")

USAGE = f"""\
{PROG} OP [MESH] [OP options] [{SEPARATOR} OP [OP options]]... REGION -o OUT
       {PROG} --pipeline STEPS.txt [MESH] REGION -o OUT
       {PROG} --list | {PROG} OP --help

REGION is exactly one of
  --run RUN_DIR              a `hl highlight` run (probabilities and field)
  --from FILE                a mesh written by hl-edit or hl (its .probabilities.npy / .field ride along)
  --probabilities FILE.npy   one p per vertex of MESH
  --object NAME --prompt R   run the highlighter first (its options, e.g. --clip, --iterations, pass through)
(compose brings its own: --runs R1 R2 ..., --probabilities P1 P2 ... or --labels SEG; see hl-edit compose --help)"""

EPILOG = f"""\
Lengths (--distance, --offset, --edge-length) are fractions of the bounding-box diagonal unless --absolute.
Operations are applied in order, left to right; '{SEPARATOR}' separates them. Common options may appear in any step.
Output: OUT (ply, obj, off, glb, stl), OUT.probabilities.npy (p per output vertex; PLY also stores it as the
'highlight' vertex property) and OUT.field/ when the region still has its field, so `--from OUT` chains:
  {PROG} subdivide in.obj --run r -o a.ply && {PROG} extrude a.ply --from a.ply -o b.ply
  {PROG} subdivide in.obj --run r --levels 1 {SEPARATOR} extrude --distance 0.02 -o b.ply"""


class _Parser(argparse.ArgumentParser):
    """argparse that reports mistakes as :class:`InputError` (one line, exit 2)."""

    def error(self, message):
        raise InputError(f"{message} (see {self.prog} --help)")


def _add_common(parser: argparse.ArgumentParser, regions: bool = True) -> list[str]:
    """Common options; returns their dests. ``regions=False`` leaves out the region sources
    (and the highlighter's options), for an operation that declares its own (``own_regions``)."""
    before = {a.dest for a in parser._actions}
    io = parser.add_argument_group("input and output")
    io.add_argument("mesh", nargs="?", metavar="MESH",
                    help="input mesh (optional with --from or --run: their mesh is used)")
    io.add_argument("-o", "--output", metavar="OUT", help="output mesh: .ply .obj .off .glb .stl")
    io.add_argument("--pipeline", metavar="STEPS", help="a file of steps, one 'OP [options]' per line")
    if not regions:
        return [a.dest for a in parser._actions if a.dest not in before]
    src = parser.add_argument_group("region source (exactly one)")
    src.add_argument("--run", metavar="RUN_DIR", help="a `hl highlight` run directory")
    src.add_argument("--from", dest="from_file", metavar="FILE",
                     help="a mesh with its region riding along (FILE.probabilities.npy, FILE.field/)")
    src.add_argument("--probabilities", metavar="FILE.npy", help="p per vertex of MESH")
    src.add_argument("--object", metavar="NAME", help="object name for the highlighter (with --prompt)")
    src.add_argument("--prompt", metavar="REGION", help="region to highlight (with --object)")
    src.add_argument("--save-run", metavar="RUN_DIR",
                     help="with --object/--prompt: also write the highlight's run directory "
                          "(reuse it later with --run, no re-optimising)")
    _add_highlight_options(parser)
    return [a.dest for a in parser._actions if a.dest not in before]


def _add_highlight_options(parser) -> None:
    from hl.cli_options import add_highlight_options

    add_highlight_options(parser, group_title="highlighter (with --object/--prompt)")


@dataclass
class Step:
    """One operation of the pipeline with its parsed options."""

    plugin: EditPlugin
    options: argparse.Namespace


def _op_parser(plugin: EditPlugin) -> tuple[_Parser, list[str], list[str]]:
    """The parser of ``hl-edit OP``; returns it, its op dests and its common dests."""
    description = textwrap.fill(" ".join((plugin.description or plugin.summary).split()), 100)
    region = "" if getattr(plugin, "own_regions", False) else " REGION"
    parser = _Parser(prog=f"{PROG} {plugin.name}", description=description,
                     usage=f"{PROG} {plugin.name} [MESH] [options] [{SEPARATOR} OP ...]{region} -o OUT",
                     epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    group = parser.add_argument_group(f"{plugin.name} options")
    common = _add_common(parser, regions=not getattr(plugin, "own_regions", False))
    before = {a.dest for a in parser._actions}
    try:
        plugin.add_arguments(group)
    except argparse.ArgumentError as exc:
        raise InputError(f"operation '{plugin.name}' declares an option that clashes with a common one: {exc}") from None
    own = [a.dest for a in parser._actions if a.dest not in before]
    clash = sorted(set(own) & set(common))
    if clash:
        raise InputError(f"operation '{plugin.name}' uses option names of hl-edit itself: {', '.join(clash)}")
    return parser, own, common


def _top_parser() -> tuple[_Parser, list[str]]:
    parser = _Parser(prog=PROG, usage=USAGE, description=textwrap.fill(
                     "Edit a mesh where a text-described region is: extrude, stretch, delete, select, "
                     "subdivide, remesh, decimate, transfer, and any installed plugin (hl-edit --list).", 100),
                     epilog=EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--list", action="store_true", help="list the available operations and exit")
    add_version_option(parser)
    return parser, _add_common(parser)


def _common_defaults() -> dict:
    """The default of every common option (dest -> value)."""
    parser, common = _top_parser()
    return {dest: parser.get_default(dest) for dest in common}


def _split(tokens: Sequence[str]) -> list[list[str]]:
    segments, current = [], []
    for token in tokens:
        if token == SEPARATOR:
            segments.append(current)
            current = []
        else:
            current.append(token)
    segments.append(current)
    return segments


def _read_pipeline(path: str) -> list[list[str]]:
    from hl.mesh import check_input_file

    check_input_file(path, extensions=None, what="pipeline")
    segments = []
    for number, line in enumerate(Path(path).read_text(errors="replace").splitlines(), 1):
        try:
            tokens = shlex.split(line, comments=True)
        except ValueError as exc:
            raise InputError(f"{path}:{number}: {exc}") from None
        if tokens:
            segments.append(tokens)
    if not segments:
        raise InputError(f"{path}: no steps (one 'OP [options]' per line)")
    return segments


def _print_list(registry) -> None:
    width = max((len(n) for n in registry), default=0)
    for name, entry in registry.items():
        text = entry.plugin.summary if entry.plugin else f"(failed to load: {entry.error})"
        print(f"{name.ljust(width)}  {text}")


def parse(argv: Sequence[str]) -> tuple[list[Step], argparse.Namespace] | None:
    """Parse a command line into steps and the merged common options.

    Returns None when a help or list request was answered.
    """
    argv = list(argv)
    registry = discover()
    segments = _split(argv)
    if any(not seg for seg in segments):
        raise InputError(f"empty step: '{SEPARATOR}' must sit between two operations")
    common_parts: list[tuple[argparse.Namespace, dict]] = []
    steps: list[Step] = []

    def parse_op(tokens):
        plugin = get_plugin(tokens[0], registry)
        parser, own, common = _op_parser(plugin)
        ns = parser.parse_args(tokens[1:])
        op_ns = argparse.Namespace(**{d: getattr(ns, d) for d in own})
        steps.append(Step(plugin, op_ns))
        common_parts.append((ns, {d: parser.get_default(d) for d in common}))

    first = segments[0]
    if first[0].startswith("-"):
        if any(t in ("-h", "--help") for t in first) or not argv:
            _top_parser()[0].print_help()
            return None
        parser, common = _top_parser()
        ns = parser.parse_args(first)
        if ns.list:
            _print_list(registry)
            return None
        common_parts.append((ns, {d: parser.get_default(d) for d in common}))
        rest = segments[1:]
        if ns.pipeline is None:
            raise InputError(f"no operation given (the first word names one: {PROG} OP ...; see {PROG} --list)")
    else:
        parse_op(first)
        rest = segments[1:]
    for seg in rest:
        if seg[0].startswith("-"):
            raise InputError(f"'{SEPARATOR}' must be followed by an operation name, got '{seg[0]}'")
        parse_op(seg)
    merged = _merge(common_parts)
    if merged.pipeline is not None:
        if steps:
            raise InputError("give the operations on the command line or in --pipeline, not both")
        for seg in _read_pipeline(merged.pipeline):
            if seg[0].startswith("-"):
                raise InputError(f"{merged.pipeline}: each line must start with an operation name, got '{seg[0]}'")
            parse_op(seg)
        merged = _merge(common_parts)
    return steps, merged


def _merge(parts: list[tuple[argparse.Namespace, dict]]) -> argparse.Namespace:
    """One value per common option across steps; the same option with two values is an error."""
    merged = {}
    defaults = _common_defaults()  # every common option, also when no step declared some (own_regions)
    for ns, dflt in parts:
        for dest, default in dflt.items():
            value = getattr(ns, dest)
            if value == default:
                continue
            if dest in merged and merged[dest] != value:
                name = "MESH" if dest == "mesh" else "--" + ("from" if dest == "from_file" else dest.replace("_", "-"))
                raise InputError(f"{name} given twice with different values ({merged[dest]!r} and {value!r})")
            merged[dest] = value
    out = argparse.Namespace(**defaults)
    for dest, value in merged.items():
        setattr(out, dest, value)
    out._given = set(merged)
    return out


# ---------------------------------------------------------------- inputs and outputs

_SOURCES = ("run", "from_file", "probabilities")


def _check_sources(ns: argparse.Namespace, own_regions: bool = False) -> str:
    """The region source given; ``own_regions``: the first step brings its own regions (compose)."""
    given = [s for s in _SOURCES if getattr(ns, s) is not None]
    if ns.object is not None or ns.prompt is not None:
        if ns.object is None or ns.prompt is None:
            raise InputError("--object and --prompt go together (the highlighter needs both)")
        given.append("object")
    names = {"run": "--run", "from_file": "--from", "probabilities": "--probabilities",
             "object": "--object/--prompt"}
    if len(given) > 1:
        raise InputError(f"give exactly one region source, got {' and '.join(names[g] for g in given)}")
    if own_regions:
        if given:
            raise InputError(f"the first operation brings its own regions, so {names[given[0]]} has no use here")
        if ns.mesh is None:
            raise InputError("the first operation brings its own regions and needs an input MESH")
        return "mesh"
    if not given:
        hint = ""
        if ns.mesh:
            from hl.highlighted_mesh import sidecar_paths

            if sidecar_paths(ns.mesh)[0].is_file():
                hint = f" ({ns.mesh} has a region riding with it: add --from {ns.mesh})"
        raise InputError("no region given: use --run RUN_DIR, --from FILE, --probabilities FILE.npy "
                         f"or --object NAME --prompt REGION{hint}")
    source = given[0]
    if source != "object":
        stray = sorted(d for d in ns._given if d == "save_run" or d in _highlight_dests())
        if stray:
            raise InputError(f"{', '.join('--' + s.replace('_', '-') for s in stray)}: highlighter options "
                             "only apply with --object/--prompt")
    if source in ("probabilities", "object") and ns.mesh is None:
        raise InputError(f"{names[source]} needs an input MESH")
    return source


def _highlight_dests() -> set[str]:
    parser = argparse.ArgumentParser(add_help=False)
    _add_highlight_options(parser)
    return {a.dest for a in parser._actions}


def _input_paths(ns: argparse.Namespace, steps: list[Step]) -> list[Path]:
    from hl.highlighted_mesh import sidecar_paths

    paths = []
    for value in (ns.mesh, ns.from_file, ns.probabilities, ns.pipeline):
        if value is not None:
            paths.append(Path(value))
    if ns.from_file is not None:
        paths.extend(sidecar_paths(ns.from_file))
    if ns.run is not None and Path(ns.run).is_dir():
        paths.extend(Path(ns.run).iterdir())
    for step in steps:  # e.g. transfer --to OTHER: any option naming an existing file (or folder) is an input
        for value in vars(step.options).values():
            for item in value if isinstance(value, list) else [value]:
                if isinstance(item, (str, Path)) and Path(item).exists():
                    paths.append(Path(item))
                    if Path(item).is_dir():
                        paths.extend(Path(item).iterdir())
    from .wavefront import inputs_of

    return paths + [extra for path in paths for extra in inputs_of(path)]  # an OBJ's material and texture


def _output_paths(out: Path) -> list[Path]:
    from hl.highlighted_mesh import sidecar_paths

    from .wavefront import companion_paths

    return [out, *sidecar_paths(out), *(companion_paths(out) if out.suffix.lower() == ".obj" else ())]


def _check_output(ns: argparse.Namespace, steps: list[Step]) -> Path:
    from hl.atomic import check_output_dir
    from hl.mesh import MESH_EXTENSIONS

    if ns.output is None:
        raise InputError("no output given: add -o OUT.ply (or .obj .off .glb .stl)")
    out = Path(ns.output)
    if out.suffix.lower() not in MESH_EXTENSIONS:
        raise InputError(f"{out}: unsupported output format '{out.suffix or '(none)'}' "
                         f"(use one of {', '.join(MESH_EXTENSIONS)})")
    check_output_dir(out.parent)  # missing folders are made by run() right before writing
    inputs = [p.resolve() for p in _input_paths(ns, steps)]
    for written in _output_paths(out):
        target = written.resolve()
        for source in inputs:
            if target == source or source.is_relative_to(target):
                raise InputError(f"{written}: would overwrite an input ({source}); choose another -o")
    return out


def _check_inputs_exist(ns: argparse.Namespace) -> None:
    """Fail on a missing input now, not after minutes of optimisation."""
    from hl.mesh import check_input_file

    for value in (ns.mesh, ns.from_file):
        if value is not None:
            check_input_file(value)
    if ns.probabilities is not None:
        check_input_file(ns.probabilities, extensions=(".npy",), what="probabilities")
    if ns.run is not None and not Path(ns.run).is_dir():
        raise InputError(f"{ns.run}: no such run directory")


def _same_vertex_count(hm, mesh_path: str, what: str):
    """``hm``'s region on the geometry of ``mesh_path``, which must have the same vertices."""
    import numpy as np

    from hl.mesh import load_mesh

    from .region import bbox_diagonal

    mesh = load_mesh(mesh_path)
    if mesh.n_vertices != len(hm.V):
        raise InputError(f"{mesh_path} has {mesh.n_vertices} vertices but the region from {what} has "
                         f"{len(hm.V)}; to move a region onto another meshing use `{PROG} transfer --to`")
    gap = float(np.abs(mesh.V - hm.V).max())
    if gap > 1e-4 * bbox_diagonal(hm.V):
        log.warning("%s: vertices differ from those of %s by up to %.3g; using %s's geometry with that region",
                    mesh_path, what, gap, mesh_path)
    return hm.replace(V=mesh.V, F=mesh.F)


def load_region(ns: argparse.Namespace, source: str):
    """The input :class:`~hl.highlighted_mesh.HighlightedMesh` for the chosen source."""
    from hl.highlighted_mesh import HighlightedMesh

    if source == "from_file":
        hm = HighlightedMesh.load(ns.from_file)
        if ns.mesh is not None and Path(ns.mesh).resolve() != Path(ns.from_file).resolve():
            hm = _same_vertex_count(hm, ns.mesh, f"--from {ns.from_file}")
        return hm
    if source == "probabilities":
        return HighlightedMesh.load(ns.mesh, probabilities=ns.probabilities)
    if source == "mesh":  # the first step brings its own regions (own_regions): start with none
        import numpy as np

        from hl.mesh import load_mesh

        mesh = load_mesh(ns.mesh)
        return HighlightedMesh(mesh.V, mesh.F, np.zeros(mesh.n_vertices, np.float32))
    if source == "run":
        from hl.run_dir import load_run

        hm = load_run(ns.run)
        return hm if ns.mesh is None else _same_vertex_count(hm, ns.mesh, f"--run {ns.run}")
    # --object/--prompt: optimise first
    import hl
    from hl.cli_options import config_from_args, progress_from_args
    from hl.mesh import load_mesh

    config = config_from_args(ns, object=ns.object, region=ns.prompt)
    mesh = load_mesh(ns.mesh)
    log.info("highlighting '%s' on the %s (%s)", ns.prompt, ns.object, ns.mesh)
    result = hl.highlight(mesh, object=ns.object, region=ns.prompt, config=config,
                          run_dir=ns.save_run, progress=progress_from_args(ns))
    if ns.save_run is not None:
        log.info("highlight run written to %s (reuse: --run %s)", ns.save_run, ns.save_run)
    return result.mesh


def _as_soup(hm):
    """STL keeps no shared vertices: write one vertex per corner so that p still lines up on reload."""
    import numpy as np

    corners = hm.F.ravel()
    return hm.replace(V=hm.V[corners], F=np.arange(len(corners), dtype=np.int64).reshape(-1, 3), p=hm.p[corners])


def run(steps: list[Step], ns: argparse.Namespace) -> list[Path]:
    """Load the region, apply ``steps`` in order, write the output; return the paths written."""
    from hl.highlighted_mesh import HighlightedMesh

    source = _check_sources(ns, own_regions=getattr(steps[0].plugin, "own_regions", False))
    _check_inputs_exist(ns)
    out = _check_output(ns, steps)
    hm = load_region(ns, source)
    if any(getattr(step.plugin, "uses_look", False) for step in steps):
        from .styled import with_input_look

        hm = with_input_look(hm, ns.mesh or ns.from_file)  # a run's own mesh is coloured by its highlight
    for i, step in enumerate(steps, 1):
        n_v, n_f = len(hm.V), len(hm.F)
        result = step.plugin.apply(hm, step.options)
        if not isinstance(result, HighlightedMesh):
            raise TypeError(f"operation '{step.plugin.name}' returned {type(result).__name__}, "
                            "expected a HighlightedMesh")
        hm = result
        print(f"{PROG}: step {i}/{len(steps)} {step.plugin.name}: "
              f"{n_v} -> {len(hm.V)} vertices, {n_f} -> {len(hm.F)} faces, "
              f"{int(hm.mask.sum())} in the region", file=sys.stderr)
    if out.suffix.lower() == ".stl":
        log.info("STL has no shared vertices: writing one vertex per face corner "
                 "(%s lines up with the file as it reloads)", _output_paths(out)[1].name)
        hm = _as_soup(hm)
    from hl.atomic import make_dirs

    make_dirs(out.parent)
    written = hm.save(out)
    if hm.field is None:
        log.info("no field rides with %s: later edits that create vertices will interpolate p", out)
        if source == "object" and ns.save_run is None:
            log.info("to reuse this highlight without re-optimising, add --save-run RUN_DIR")
    for path in written:
        print(path)
    return written


def _body(argv: Sequence[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:
        raise InputError(f"no operation given; usage: {PROG} OP [MESH] [options] REGION -o OUT "
                         f"(see {PROG} --help, {PROG} --list)")
    parsed = parse(argv)
    if parsed is None:
        return 0
    steps, ns = parsed
    run(steps, ns)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point of ``hl-edit``."""
    from hl.cli_common import run_cli

    return run_cli(PROG, _body, argv)


if __name__ == "__main__":
    sys.exit(main())
