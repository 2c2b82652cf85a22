"""Decimate: quadric edge-collapse simplification to a face count (pymeshlab)."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from hl.errors import InputError

from .carry import P_SOURCES, probabilities_at, report
from .meshlab import run_filter
from .plugin import EditPlugin

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh

log = logging.getLogger("edits")


def decimate(hm: "HighlightedMesh", faces: int, *, p_from: str = "auto") -> "HighlightedMesh":
    """Simplify to about ``faces`` triangles.

    Parameters
    ----------
    hm : HighlightedMesh
    faces : int >= 4
        Target face count; a mesh that already has no more is returned unchanged.
    p_from : {"auto", "field", "interpolate"}

    Returns
    -------
    HighlightedMesh
        New vertices and faces (vertices may move off the input surface,
        p is then taken at the closest surface point); field kept.
    """
    faces = int(faces)
    if faces < 4:
        raise InputError(f"target face count must be at least 4, got {faces}")
    if faces >= len(hm.F):
        log.info("decimate: the mesh already has %d faces (target %d); unchanged", len(hm.F), faces)
        return hm
    V, F = run_filter(hm.V, hm.F, "meshing_decimation_quadric_edge_collapse", targetfacenum=faces,
                      preservenormal=True, planarquadric=True, autoclean=True)
    p, how = probabilities_at(hm, V, p_from)
    report("decimate", len(V), how, f" ({len(hm.F)} -> {len(F)} faces)")
    return hm.replace(V=V, F=F, p=p)


def _add_arguments(parser) -> None:
    parser.add_argument("--faces", type=int, required=True, metavar="N", help="target number of faces")
    parser.add_argument("--p-from", choices=P_SOURCES, default="auto",
                        help="p on the new vertices: the saved field, or closest-point interpolation "
                             "(auto: the field when there is one)")


def _apply(hm, args):
    return decimate(hm, args.faces, p_from=args.p_from)


PLUGIN = EditPlugin(
    name="decimate",
    summary="simplify to --faces N triangles (quadric edge collapse, pymeshlab)",
    add_arguments=_add_arguments,
    apply=_apply,
    description="Simplify to about --faces N triangles (pymeshlab quadric edge collapse). p on the "
                "result comes from the saved field when there is one, otherwise from barycentric "
                "interpolation at the closest point of the input surface.",
)
