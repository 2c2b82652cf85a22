"""Several class probability maps -> one label per face, by graph cut.

The paper's multi-class segmentation (supplementary material): localise each
class separately with the highlighter, then initialise a graph-cut
segmentation with all classes' probabilities, so that labels follow the
predictions but are smooth and follow the mesh's creases.

Energy (faces are nodes, shared mesh edges are graph edges)::

    E(l) = sum_f a_f * -log(max(q_f[l_f], 0.5 / K))  +  λ * sum_(f,g) w_fg [l_f != l_g]

with ``a_f`` the face's share of the area, ``q_f`` its normalised class
probabilities (:mod:`segmentation.unary`) and ``w_fg`` the crease-aware
edge weight (:mod:`segmentation.graph`). Minimised by alpha-expansion
(:mod:`segmentation.alpha_expansion`), started from the per-face argmax (without its
specks of a few faces, when that is cheaper); on graphs of more than
:data:`~segmentation.multilevel.PLAIN_BELOW` faces by its coarse-to-fine form
(:mod:`segmentation.multilevel`), which reaches nearly the same energy many times faster.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from hl.errors import InputError

from .alpha_expansion import alpha_expansion, potts_energy
from .cleanup import connected_parts, merge_small_parts
from .graph import CONVEX_WEIGHT, FaceGraph, face_graph
from .multilevel import PLAIN_BELOW, multilevel_expansion
from .unary import NONE_NAME, data_costs, face_probabilities, normalize_rows, stack_probabilities, with_none_class

log = logging.getLogger("segmentation")

#: Default λ, calibrated with benchmarks/eval_segmentation.py on degraded ground truth.
SMOOTHNESS = 0.02
#: Graph-cut solvers: "auto" = coarse-to-fine above multilevel.PLAIN_BELOW faces, plain below;
#: "plain" = alpha-expansion on the whole graph (the reference); "multilevel" = coarse-to-fine always.
SOLVERS = ("auto", "plain", "multilevel")


@dataclass
class Segmentation:
    """A labelling of a mesh's faces and how it was obtained.

    Attributes
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    labels : (m,) int64
        Index into ``names`` per face.
    names : list of str
        Class names; the last one is ``"none"`` when the none label was used.
    face_probabilities : (m, K) float64
        Normalised class probabilities per face (the data term's input).
    argmax : (m,) int64
        Per-face argmax of ``face_probabilities`` (the graph cut's start).
    smoothness : float
        λ.
    energy_before, energy_after : float
        Energy of the argmax labelling and of the graph cut's result.
    energy_final : float
        Energy of ``labels`` (after the optional clean-up; equals
        ``energy_after`` without it).
    cycles, moves : int
        Alpha-expansion sweeps and min cuts.
    seconds : float
        Graph cut wall time.
    min_part : float
        Clean-up threshold used (fraction of the area; 0 = none).
    solver : str
        The solver that ran: ``"plain"`` or ``"multilevel"``.
    timings : dict of str -> float
        Seconds spent in each stage of :func:`segment`: ``validation``, ``unary``
        (data term), ``graph`` (face graph), ``cut`` (start, solver, clean-up).
    """

    V: np.ndarray
    F: np.ndarray
    labels: np.ndarray
    names: list
    face_probabilities: np.ndarray
    argmax: np.ndarray
    smoothness: float
    energy_before: float
    energy_after: float
    energy_final: float
    cycles: int
    moves: int
    seconds: float
    min_part: float = 0.0
    solver: str = "plain"
    timings: dict = field(default_factory=dict)
    graph: FaceGraph | None = field(default=None, repr=False)

    @property
    def n_classes(self) -> int:
        return len(self.names)

    @property
    def face_area(self) -> np.ndarray:
        """(m,) float64 face areas."""
        tri = self.V[self.F]
        return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)

    def area_share(self) -> np.ndarray:
        """(K,) float64: each class's share of the surface area."""
        area = self.face_area
        total = area.sum()
        return np.bincount(self.labels, weights=area, minlength=self.n_classes) / (total if total > 0 else 1.0)

    def vertex_labels(self) -> np.ndarray:
        """(n,) int64: per vertex, the label covering most of the area of its faces (-1 if unused)."""
        return vertex_labels(self.F, self.labels, self.face_area, len(self.V), self.n_classes)

    def n_parts(self) -> int:
        """Number of connected parts (connected sets of faces with one label)."""
        g = self.graph if self.graph is not None else face_graph(self.V, self.F)
        return connected_parts(self.labels, g.edges)[0]

    def summary(self) -> str:
        """One line: energies, cycles, time."""
        text = (f"graph cut (λ={self.smoothness:g}, {self.solver}): energy {self.energy_before:.6g} -> "
                f"{self.energy_after:.6g} in {self.cycles} cycles ({self.moves} moves, {self.seconds:.2f} s)")
        if self.min_part > 0:
            text += f"; after merging parts < {self.min_part:g} of the area: {self.energy_final:.6g}"
        return text

    def save(self, out_dir, render: bool = True):
        """Write every output into ``out_dir`` (see :func:`segmentation.export.export_segmentation`)."""
        from .export import export_segmentation

        return export_segmentation(self, out_dir, render=render)


class _Stopwatch:
    """Seconds per named stage: ``lap(name)`` adds the time since the previous lap to ``laps[name]``."""

    def __init__(self):
        self.laps: dict = {}
        self._last = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = self.laps.get(name, 0.0) + now - self._last
        self._last = now


def vertex_labels(F: np.ndarray, labels: np.ndarray, area: np.ndarray, n_vertices: int, n_classes: int) -> np.ndarray:
    """Per-vertex label by area-weighted vote of the incident faces.

    Returns
    -------
    (n,) int64, -1 for vertices no face uses.
    """
    votes = np.zeros((n_vertices, n_classes))
    w = np.maximum(np.asarray(area, dtype=np.float64), 1e-300)  # zero-area faces still vote
    for c in range(3):
        np.add.at(votes, (F[:, c], labels), w)
    out = np.argmax(votes, axis=1).astype(np.int64)
    out[votes.sum(axis=1) == 0] = -1
    return out


def check_names(names, n_classes: int, none_label: bool = False) -> list:
    """Validate class names: one per map, non-empty, unique (and not "none" when it is added)."""
    names = [str(n) for n in names]
    if len(names) != n_classes:
        raise InputError(f"{len(names)} class names for {n_classes} probability maps")
    for n in names:
        if not n.strip():
            raise InputError("class names must not be empty")
    seen = set()
    for n in names:
        if n in seen:
            raise InputError(f"class name '{n}' given twice")
        seen.add(n)
    if none_label and NONE_NAME in seen:
        raise InputError(f"class name '{NONE_NAME}' is reserved for --none-label")
    return names


def start_labels(argmax: np.ndarray, unary: np.ndarray, graph: FaceGraph, weights: np.ndarray) -> np.ndarray:
    """Where the graph cut starts: the per-face argmax (m,) int64, without its specks when that is cheaper.

    Salt-and-pepper in the argmax makes a long, expensive boundary; starting
    without the specks spares the first moves from swallowing and re-carving
    whole regions. The moves are exact either way.
    """
    despeckled = merge_small_parts(argmax, graph.edges, graph.length, graph.area, 1e-4)
    if potts_energy(despeckled, unary, graph.edges, weights) < potts_energy(argmax, unary, graph.edges, weights):
        return despeckled
    return argmax


def segment(V, F, probabilities, names=None, smoothness: float = SMOOTHNESS, none_label: bool = False,
            min_part: float = 0.0, convex_weight: float = CONVEX_WEIGHT, clamp: float | None = None,
            graph: FaceGraph | None = None, max_cycles: int = 20, solver: str = "auto",
            seed: int = 0) -> Segmentation:
    """Label every face with one of K classes from K per-vertex probability maps.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    probabilities : (n, K) array_like, or sequence of K (n,) arrays
        Per-vertex probability of each class (independent maps in [0, 1],
        e.g. one highlighter run per class).
    names : sequence of K str, optional
        Default ``class0 ... class{K-1}``.
    smoothness : float
        λ >= 0; 0 gives the per-face argmax exactly.
    none_label : bool
        Add a "none" class that wins where no class reaches 0.5.
    min_part : float
        After the cut, merge connected parts smaller than this fraction of the
        surface area into their best neighbour (0 = off).
    convex_weight : float
        How much convex creases attract cuts relative to concave ones.
    clamp : float, optional
        Probability floor of the data term (default ``0.5 / K``, K counting "none").
    graph : FaceGraph, optional
        Reuse a graph already built for (V, F).
    max_cycles : int
    solver : {"auto", "plain", "multilevel"}
        ``"plain"``: alpha-expansion on the whole graph. ``"multilevel"``:
        coarse-to-fine alpha-expansion (:mod:`segmentation.multilevel`), within
        0.14 % of plain's energy on the benchmark's hard 1.3M-face maps and 3.5-47x
        faster there. ``"auto"`` (default): multilevel above ``multilevel.PLAIN_BELOW``
        faces, plain below.
    seed : int
        Of the multilevel solver's clusters (same seed, same labels).

    Returns
    -------
    Segmentation

    Examples
    --------
    >>> seg = segment(V, F, np.stack([p_head, p_body], 1), names=["head", "body"])  # doctest: +SKIP
    >>> seg.labels.shape, seg.energy_after <= seg.energy_before                     # doctest: +SKIP
    ((2000,), True)
    """
    from hl.mesh import validate_mesh

    clock = _Stopwatch()
    mesh = validate_mesh(V, F)
    V, F = mesh.V, mesh.F
    if isinstance(probabilities, np.ndarray) and probabilities.ndim == 1:
        probabilities = [probabilities]
    n_maps = probabilities.shape[1] if isinstance(probabilities, np.ndarray) and probabilities.ndim == 2 \
        else len(probabilities)
    names = check_names(names if names is not None else [f"class{k}" for k in range(n_maps)], n_maps, none_label)
    P = stack_probabilities(probabilities, len(V), names)
    if not (np.isfinite(smoothness) and smoothness >= 0):
        raise InputError(f"smoothness must be a number >= 0, got {smoothness}")
    if not (0 <= min_part < 1):
        raise InputError(f"min_part must lie in [0, 1), got {min_part}")
    if solver not in SOLVERS:
        raise InputError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    clock.lap("validation")

    Q = face_probabilities(F, P)
    if none_label:
        Q = with_none_class(Q)
        names = names + [NONE_NAME]
    Q = normalize_rows(Q)
    clock.lap("unary")
    if graph is None:
        graph = face_graph(V, F, convex_weight)
    elif graph.n_faces != len(F):
        raise ValueError("graph was built for another mesh")
    clock.lap("graph")
    unary = data_costs(Q, graph.area, clamp)
    weights = float(smoothness) * graph.weight
    argmax = np.argmax(Q, axis=1).astype(np.int64)
    clock.lap("unary")

    init = start_labels(argmax, unary, graph, weights) if smoothness > 0 else argmax
    if solver == "plain":
        result = alpha_expansion(unary, graph.edges, weights, init=init, max_cycles=max_cycles)
    else:
        result = multilevel_expansion(unary, graph.edges, weights, init=init, max_cycles=max_cycles, seed=seed,
                                      plain_below=0 if solver == "multilevel" else PLAIN_BELOW)
    labels = result.labels
    before = potts_energy(argmax, unary, graph.edges, weights)
    final = result.energy_after
    if min_part > 0:
        labels = merge_small_parts(labels, graph.edges, graph.length, graph.area, min_part)
        final = potts_energy(labels, unary, graph.edges, weights)
    clock.lap("cut")
    seg = Segmentation(V=V, F=F, labels=labels, names=names, face_probabilities=Q, argmax=argmax,
                       smoothness=float(smoothness), energy_before=before, energy_after=result.energy_after,
                       energy_final=final, cycles=result.cycles, moves=result.moves, seconds=result.seconds,
                       min_part=float(min_part), solver=result.solver, timings=clock.laps, graph=graph)
    log.debug("%s", seg.summary())
    return seg
