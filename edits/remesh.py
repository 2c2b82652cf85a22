"""Remesh: isotropic remeshing to a target edge length (pymeshlab).

All vertices are new, so p comes from the field when the mesh has one and
otherwise from closest-point interpolation on the input surface.

pymeshlab's ``meshing_isotropic_explicit_remeshing`` takes ``targetlen``
and ``maxsurfdist`` either as ``PercentageValue`` (percent of the bounding
box diagonal: ``1`` means 1 %, not 100 %) or as ``PureValue`` (mesh
units). We always hand it ``PureValue`` in mesh units, converting our
fraction-of-diagonal convention ourselves, so nothing depends on which
box pymeshlab measures.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hl.errors import InputError

from .carry import P_SOURCES, probabilities_at, report
from .meshlab import run_filter
from .plugin import EditPlugin
from .region import bbox_diagonal, to_mesh_units

if TYPE_CHECKING:
    from hl.highlighted_mesh import HighlightedMesh

#: Refuse edge lengths that would make more than this many faces (estimated from the area).
MAX_FACES = 20_000_000


def remesh(hm: "HighlightedMesh", edge_length: float = 0.01, *, absolute: bool = False,
           iterations: int = 10, feature_angle: float = 30.0, max_surface_distance: float | None = None,
           p_from: str = "auto") -> "HighlightedMesh":
    """Isotropic remeshing to ``edge_length``.

    Parameters
    ----------
    hm : HighlightedMesh
    edge_length : float
        Target edge length as a fraction of the bounding-box diagonal (mesh
        units if ``absolute``).
    absolute : bool
    iterations : int
        Remeshing passes.
    feature_angle : float
        Degrees; sharper creases are kept.
    max_surface_distance : float, optional
        Largest allowed deviation from the input surface, same units as
        ``edge_length``; default the edge length itself.
    p_from : {"auto", "field", "interpolate"}

    Returns
    -------
    HighlightedMesh
        New vertices and faces; field kept.
    """
    import numpy as np
    import pymeshlab

    length = to_mesh_units(edge_length, hm.V, absolute, "edge length")
    if not length > 0:
        raise InputError(f"edge length must be positive, got {edge_length}")
    if int(iterations) < 1:
        raise InputError(f"iterations must be at least 1, got {iterations}")
    tri = hm.V[hm.F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    estimate = area / (np.sqrt(3) / 4 * length ** 2)
    if estimate > MAX_FACES:
        raise InputError(f"edge length {length:.4g} would make about {estimate:,.0f} faces "
                         f"(limit {MAX_FACES:,}); choose a longer edge")
    surf = length if max_surface_distance is None else to_mesh_units(max_surface_distance, hm.V, absolute,
                                                                     "max surface distance")
    V, F = run_filter(hm.V, hm.F, "meshing_isotropic_explicit_remeshing",
                      targetlen=pymeshlab.PureValue(length), iterations=int(iterations),
                      featuredeg=float(feature_angle), checksurfdist=True,
                      maxsurfdist=pymeshlab.PureValue(float(surf)))
    p, how = probabilities_at(hm, V, p_from)
    report("remesh", len(V), how, f" (edge length {length:.4g} = {length / bbox_diagonal(hm.V):.4g} of the diagonal)")
    return hm.replace(V=V, F=F, p=p)


def _add_arguments(parser) -> None:
    parser.add_argument("--edge-length", type=float, default=0.01, metavar="L",
                        help="target edge length, fraction of the bounding-box diagonal (default %(default)s)")
    parser.add_argument("--absolute", action="store_true", help="--edge-length is in mesh units")
    parser.add_argument("--remesh-iterations", type=int, default=10, metavar="N",
                        help="remeshing passes (default %(default)s)")
    parser.add_argument("--feature-angle", type=float, default=30.0, metavar="DEG",
                        help="keep creases sharper than this (default %(default)s)")
    parser.add_argument("--p-from", choices=P_SOURCES, default="auto",
                        help="p on the new vertices: the saved field, or closest-point interpolation "
                             "(auto: the field when there is one)")


def _apply(hm, args):
    return remesh(hm, args.edge_length, absolute=args.absolute, iterations=args.remesh_iterations,
                  feature_angle=args.feature_angle, p_from=args.p_from)


PLUGIN = EditPlugin(
    name="remesh",
    summary="isotropic remeshing to a target edge length (pymeshlab)",
    add_arguments=_add_arguments,
    apply=_apply,
    description="Isotropic remeshing (pymeshlab meshing_isotropic_explicit_remeshing) to --edge-length, "
                "a fraction of the bounding-box diagonal (mesh units with --absolute). p on the new "
                "vertices comes from the saved field when there is one, otherwise from barycentric "
                "interpolation at the closest point of the input surface.",
)
