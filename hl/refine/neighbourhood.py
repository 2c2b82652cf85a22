"""Where a click acts: its own vertex, and the part of the wrong region the surface evidence gives it.

A click says "this vertex is in" (or "out"). If the current prediction
already agrees, the click only pins its vertex. If it disagrees, the click
landed in a *wrong-side region*: the connected stretch of surface that the
prediction puts on the other side. The click spreads through that region
only, never across the prediction's boundary (the other side already
agrees with it), and only as far as three pieces of evidence allow:

- **depth**: the geodesic distance from the current boundary. A vertex no
  deeper in the region than the click is on the click's side of it; deeper
  ones may be the part the region rightly holds (a click just outside a
  true edge sits at the full depth of the spill, and what lies deeper is the
  true part). The weight is 1 up to the click's depth and falls to 0 at
  ``DEPTH_SLACK`` times it; a click next to the boundary counts as
  ``MIN_DEPTH`` deep, so it still moves the boundary past itself. An
  opposite click nearer than the prediction's boundary (or than the reach,
  where no boundary lies within it) is the nearer boundary: the true edge
  runs between the two clicks. So a click beside an opposite one, deep in
  what that one's spread claimed past the true edge, counts as next to the
  boundary, and its spread stays a band along the prediction's boundary
  instead of the half of the over-claim on its side of the bisector, which
  follows the true edge only near the two clicks.
- **distance along the surface** from the click, in crease-grown costs
  (:mod:`hl.refine.surface`: concave folds cost many times their length),
  so the spread stops at creases and never jumps a gap between two surfaces
  that are close in space. The weight is 1 up to half the click's reach and
  falls linearly to 0 at it; the reach is ``SPREAD`` times the click's depth,
  at most ``reach`` (a share of the bounding-box diagonal): a click deep
  inside a wholly wrong region clears all of it, a click near its edge a
  band along the edge.
- **other clicks**: a vertex closer (in the same costs) to an opposite click
  than to this one is left to that one. The weight falls from 1, where the
  vertex is nearer this click by ``BISECTOR`` of the two clicks' separation,
  to 0 where it is equally near both; so two opposite clicks on neighbouring
  vertices, one each side of a true edge, still each spread away from the
  other (a ratio of the two distances would give both nothing).

**Swapped sides.** Two opposite clicks within ``PARTNER`` mean edges of each
other, both next to the boundary of the fit the clicks started from (no
farther from it than ``MIN_DEPTH``, on either side), with the "in" click
farther outside that fit's region than the "out" one, say that the fit drew
its boundary there but had the two sides swapped: what lies on each click's
wrong side is wrong beyond the click's depth. That holds for a pair astride
the fit's boundary, each correcting the fit, and for a pair on one side of it,
where the fit's boundary ran a ring off the true one (the wrong part,
next to the right one). Each of the two then spreads to the full ``reach``
without the depth limit, also once it is obeyed (from its vertex, through
its own side, into the wrong side beyond), and decides no more than before
(the network carries the rest, under the guard's watch). Two clicks in the
fit's order (the "in" one nearer its inside: a boundary an "out" click
pushed a ring too far, put back by an "in" click beside it) correct where
the boundary runs, not its sides, and are not a pair.

The field is then pulled towards the click's label on these vertices, with
their weights, and held where it was everywhere else (``hold``): what the
click does not reach, it does not change.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .surface import SurfaceGraph

#: A click next to the boundary counts as this deep (share of the bounding-box diagonal): about two
#: rings on meshes of 5-15k vertices (mean edge 0.7-1.1 % of the diagonal on PSB Human and L-PSB airplanes).
MIN_DEPTH = 0.02
#: A click reaches along the surface this many times its depth (at most ``reach``). What a first click decides
#: (no deeper than itself) is right almost everywhere, so reaching farther along the error pays
#: (docs/refine.md, benchmarks/bench_click_claims.py).
SPREAD = 4.0
#: The weight falls from 1 at the click's depth to 0 at this many times it. Deeper than a click just outside a
#: true edge lies the true part: there a first click's weight was 60% right at 1.5, 75% at 1.25.
DEPTH_SLACK = 1.25
#: Towards an opposite click the weight falls from 1 to 0 over this share of the two clicks' separation,
#: reaching 0 where the vertex is equally near both.
BISECTOR = 0.5
#: Along the surface the weight is 1 up to 1 - 1/FLAT of the click's reach, then falls linearly to 0.
FLAT = 2.0
#: Two opposite clicks this many mean edges apart or closer can be a pair on swapped sides.
PARTNER = 3.0


@dataclass
class ClickTargets:
    """What the click term pulls the field towards.

    Attributes
    ----------
    vertices : (k,) int64
        Constrained vertices: the clicks and what they spread to.
    targets : (k,) float32
        1 for "in", 0 for "out".
    weights : (k,) float32 in (0, 1]
        1 at a clicked vertex, falling to 0 where the evidence ends.
    hold : (n,) float32 in [0, 1]
        Per vertex of the mesh, how strongly the field is held where it was:
        ``1 - weight`` on constrained vertices (0 at the clicks), 1 elsewhere.
    clicked : (k,) bool
        Which of ``vertices`` are the clicks themselves.
    decided : (k,) bool
        Which of ``vertices`` the clicks decide (:mod:`hl.refine.snap` settles them): the clicks, and
        where a click's weight is 1 no deeper than the click itself lies (not the ``MIN_DEPTH`` a
        click next to the boundary counts as).
    spreads : list of dict
        Per click: ``vertex``, ``label`` ("in"/"out"), ``wrong`` (whether the prediction disagreed),
        ``swapped`` (one of a pair on swapped sides), ``depth`` and ``reach`` (shares of the diagonal),
        ``vertices`` (how many it spread to).
    """

    vertices: np.ndarray
    targets: np.ndarray
    weights: np.ndarray
    hold: np.ndarray
    clicked: np.ndarray
    decided: np.ndarray
    spreads: list = field(default_factory=list)


def _distances(graph, sources: np.ndarray, limit: float) -> np.ndarray:
    """(n,) shortest distance in ``graph`` to the nearest source (bool (n,)), inf beyond ``limit``."""
    from scipy.sparse.csgraph import dijkstra

    if not sources.any():
        return np.full(graph.shape[0], np.inf)
    return dijkstra(graph, directed=False, indices=np.flatnonzero(sources), min_only=True, limit=limit)


def _reaches(weight: np.ndarray) -> np.ndarray:
    """(n,) bool: where a click's weight lets go of the hold, whose float32 ``1 - weight`` is below 1.

    Float dust (a weight of 1e-15 where a vertex lies at the very end of the reach) holds fully, so
    it is not reached either: the guard counts a flip there as collateral, and the surface
    correction, which moves only what the clicks reach, leaves it alone.
    """
    return (1.0 - weight).astype(np.float32) < 1.0


def swapped_pairs(surface: SurfaceGraph, clicks: np.ndarray, labels: np.ndarray, start: np.ndarray) -> np.ndarray:
    """(k,) bool: which clicks are one of a pair on swapped sides of the start fit's boundary (module text).

    Parameters
    ----------
    surface : SurfaceGraph
    clicks : (k,) int64
        Clicked vertex ids.
    labels : (k,) bool
        True for "in".
    start : (n,) bool
        The prediction of the fit the clicks started from.
    """
    floor = MIN_DEPTH * surface.diagonal
    # how far outside the start's region each click lies (negative: inside it); inf beyond the floor
    outward = _distances(surface.lengths, start, floor)[clicks] - _distances(surface.lengths, ~start, floor)[clicks]
    near_boundary = np.isfinite(outward)
    partner = PARTNER * float(surface.length.mean())
    paired = np.zeros(len(clicks), bool)
    for i in np.flatnonzero(near_boundary & labels):
        source = np.zeros(surface.n, bool)
        source[clicks[i]] = True
        beside = np.isfinite(_distances(surface.lengths, source, partner)[clicks])
        mates = beside & near_boundary & ~labels & (outward < outward[i])  # "out" clicks nearer the start's inside
        if mates.any():
            paired[i] = True
            paired[mates] = True
    return paired


def click_targets(surface: SurfaceGraph, include: np.ndarray, exclude: np.ndarray, mask: np.ndarray,
                  reach: float, start: np.ndarray | None = None) -> ClickTargets:
    """Constrained vertices, their labels and weights for some clicks on a prediction.

    Parameters
    ----------
    surface : SurfaceGraph
        Of the mesh (:func:`hl.refine.surface.surface_graph`).
    include, exclude : (k,) int64
        Clicked vertex ids, disjoint.
    mask : (n,) bool
        The current prediction (p >= threshold) the clicks correct.
    reach : float
        The farthest a click spreads, as a share of the bounding-box diagonal; 0 constrains the
        clicked vertices only.
    start : (n,) bool, optional
        The prediction of the fit the clicks started from (before the first refinement), for the
        pairs on swapped sides; None reads no pairs.

    Returns
    -------
    ClickTargets
    """
    from scipy.sparse.csgraph import dijkstra

    n = surface.n
    mask = np.asarray(mask, bool)
    clicks = np.concatenate([include, exclude]).astype(np.int64)
    labels = np.concatenate([np.ones(len(include), bool), np.zeros(len(exclude), bool)])
    weight = np.zeros(n)
    target = np.zeros(n, bool)
    decided = np.zeros(n, bool)
    limit = reach * surface.diagonal
    spreads = []
    wrong = mask[clicks] != labels
    swapped = swapped_pairs(surface, clicks, labels, start) if start is not None and limit > 0 \
        else np.zeros(len(clicks), bool)
    if limit > 0 and (wrong.any() or swapped.any()):
        slack = DEPTH_SLACK * limit
        depth_of = {True: _distances(surface.lengths, mask, slack),  # in "in"-clicks' regions: from the highlight
                    False: _distances(surface.lengths, ~mask, slack)}
        opposite_distance = {}
    for c, label, is_wrong, is_swapped in zip(clicks.tolist(), labels.tolist(), wrong.tolist(), swapped.tolist()):
        record = {"vertex": c, "label": "in" if label else "out", "wrong": is_wrong, "swapped": is_swapped,
                  "depth": 0.0, "reach": 0.0, "vertices": 1}
        spreads.append(record)
        if limit <= 0 or not (is_wrong or is_swapped):
            continue
        region = np.flatnonzero(mask != label)  # the wrong-side region, as the prediction has it
        depth_all = depth_of[label]
        bounded = bool(np.isfinite(depth_all[c]))  # else no boundary within reach: depth says nothing
        others = labels != label
        if others.any() and label not in opposite_distance:
            sources = np.zeros(n, bool)
            sources[clicks[others]] = True
            opposite_distance[label] = _distances(surface.costs, sources, 2 * limit)
        opposite = opposite_distance[label] if others.any() else None
        nearest = min(depth_all[c], opposite[c]) if opposite is not None else depth_all[c]  # an opposite click bounds it too
        depth = float(np.clip(nearest, MIN_DEPTH * surface.diagonal, limit)) if np.isfinite(nearest) else limit
        radius = limit if is_swapped else min(limit, SPREAD * depth)
        along = np.full(n, np.inf)
        if is_swapped:  # from the click (obeyed, perhaps, behind its own strip) into the wrong side
            along[region] = dijkstra(surface.costs, directed=False, indices=c, limit=radius)[region]
            along[c] = 0.0
        else:
            local = np.searchsorted(region, c)
            along[region] = dijkstra(surface.costs[region][:, region], directed=False, indices=local, limit=radius)
        w = np.clip(FLAT * (1.0 - along / radius), 0.0, 1.0)
        if bounded and not is_swapped:
            w *= np.clip((DEPTH_SLACK - depth_all / depth) / (DEPTH_SLACK - 1.0), 0.0, 1.0)
        if opposite is not None:  # leave to an opposite click what is nearer to it
            separation = max(float(min(opposite[c], 2 * limit)), 1e-30)
            with np.errstate(invalid="ignore"):  # inf - inf where neither reaches: weight 0 there anyway
                nearer = opposite - along
            nearer[np.isnan(nearer)] = -1.0
            w *= np.clip(nearer / (BISECTOR * separation), 0.0, 1.0)
        w[c] = 1.0
        sure = w >= 1.0
        if bounded:
            sure &= depth_all <= depth_all[c]
        better = w > weight
        weight[better], target[better], decided[better] = w[better], label, sure[better]
        record.update(depth=depth / surface.diagonal, reach=radius / surface.diagonal, vertices=int(_reaches(w).sum()))
    weight[clicks], target[clicks], decided[clicks] = 1.0, labels, True  # a click holds its own vertex
    hold = (1.0 - weight).astype(np.float32)
    vertices = np.flatnonzero(hold < 1.0)  # reached where the hold lets go (_reaches)
    clicked = np.zeros(n, bool)
    clicked[clicks] = True
    return ClickTargets(vertices.astype(np.int64), target[vertices].astype(np.float32),
                        weight[vertices].astype(np.float32), hold, clicked[vertices], decided[vertices], spreads)
