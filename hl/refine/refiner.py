"""Refinement by clicks: continue a highlight from its field with the clicks, then the run's guidance.

:func:`refine` reads a finished (or interrupted) run, starts the field's
network from the run's weights with a fresh Adam (field files hold no
optimiser state), works out what each click reaches
(:mod:`hl.refine.neighbourhood`: the wrong-side region it lands in, as far
as depth, creases and distance allow), and optimises in two phases:

1. ``click_iterations`` *click-only* iterations: the click term and the
   hold term alone, evaluated at vertices, no rendering, no guidance (a few
   milliseconds each), at ``click_lr``;
2. ``iterations`` *guided* iterations: the run's guidance (CLIP) on rendered
   views plus the same two terms, at ``lr``, so the guidance has its say
   near the new boundary;

and then settles on the surface what the network could not draw
(:mod:`hl.refine.snap`): every vertex a click decides that the field still
puts on the other side gets a log-odds offset, stored with the field as a
:class:`~hl.field_correction.SurfaceCorrection`; where the guard kept the
source network, so do the network's moves within the clicks' reach.

It writes a new ordinary run directory; the source run is only read. What
a click does not change (rasteriser, anchors, views, CLIP and its text
embedding, the surface graph) is kept for the next refinement of the same
mesh in the same process (:mod:`hl.refine.session`).
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .clicks import check_vertex_ids, merge_clicks, snap_to_vertices
from .snap import click_offsets

log = logging.getLogger("hl")

#: Accepted names for ``refine(guidance=...)``.
GUIDANCE_CHOICES = ("run", "none")
#: While a clicked vertex is on the wrong side after the click-only iterations, this many more follow ...
EXTRA_CLICK_ITERATIONS = 10
#: ... up to this many times ``click_iterations`` in all.
MAX_CLICK_FACTOR = 3
#: The click-only learning rate ramps up over this many iterations: a fresh Adam's first steps move every
#: weight by the full rate whatever its gradient, and the whole field lurches (measured: 4-6 times the
#: collateral of the click's own reach at the first check, on PSB Human).
CLICK_WARMUP = 10
#: The extra click-only iterations stop once the best field checked is this many iterations old: more
#: of the same gains nothing then.
PATIENCE = 20
#: The refinement checks the field (where it can flip) every this many iterations (and at the end of
#: each phase) and ends with the best field checked (:class:`hl.refine.guard.Guard`).
CHECK_EVERY = 10


@dataclass
class RefineConfig:
    """Settings of a refinement (the ``**options`` of :func:`refine`)."""

    iterations: int = 0
    """Guided iterations: the run's guidance (CLIP: a forward and backward pass each) plus the click
    and hold terms, after the click-only ones. 0 = the clicks alone (CLIP is not even loaded)."""
    click_iterations: int = 40
    """Click-only iterations first: the click and hold terms without rendering or guidance (tens of
    milliseconds each on a CPU)."""
    reach: float = 0.25
    """The farthest a click spreads along the surface, as a share of the bounding-box diagonal
    (0 = the clicked vertices only). Within it the surface evidence decides: the click's wrong-side
    region, its depth, creases (see :mod:`hl.refine.neighbourhood`)."""
    strength: float = 1.0
    """Weight of the click term against the guidance's loss."""
    hold: float = 1.0
    """Weight of the hold term, which keeps the field where it was away from the clicks (squared change
    of the log-odds from the source field's); without it, the quickest way to obey a click is to shift
    the whole field."""
    click_lr: float = 2e-3
    """Adam learning rate of the click-only iterations."""
    lr: float = 1e-4
    """Adam learning rate of the guided iterations (the paper's). A fresh Adam at a training rate such
    as a TargetGuidance fit's 2e-3 overshoots against the guidance."""
    seed: int | None = None
    """Seed of the view sampling; None = the run's own."""
    device: str | None = None
    """'auto', 'cpu', 'cuda', 'cuda:N'; None = the run's own setting."""
    keep_clicks: bool = True
    """Keep the clicks of the refinement(s) that made the source (recorded in its field), so that
    refining a refined run never undoes earlier corrections."""

    def validate(self) -> "RefineConfig":
        def count(x):
            return isinstance(x, int) and not isinstance(x, bool) and x >= 0

        checks = [
            (count(self.iterations), "iterations must be an integer >= 0"),
            (count(self.click_iterations), "click iterations must be an integer >= 0"),
            (not count(self.iterations) or not count(self.click_iterations)
             or self.iterations + self.click_iterations >= 1, "iterations and click iterations are both 0"),
            (_number(self.reach) and 0 <= self.reach <= 1, "reach must lie in [0, 1] (share of the diagonal)"),
            (_number(self.strength) and self.strength > 0, "strength must be > 0"),
            (_number(self.hold) and self.hold >= 0, "hold must be >= 0"),
            (_number(self.lr) and self.lr > 0, "learning rate must be > 0"),
            (_number(self.click_lr) and self.click_lr > 0, "click learning rate must be > 0"),
            (self.seed is None or (isinstance(self.seed, int) and not isinstance(self.seed, bool)),
             "seed must be an integer"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)
        return self


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass
class Source:
    """What a refinement starts from.

    Attributes
    ----------
    mesh : Mesh
        The geometry (the run's input mesh file when it is still there and unchanged).
    p : (n,) float32
        The run's probabilities.
    field : HighlightField
    config : HighlightConfig
        The run's resolved configuration.
    run_dir : Path or None
        The run directory, when the source is one.
    """

    mesh: object
    p: np.ndarray
    field: object
    config: object
    run_dir: Path | None = None


def load_source(source) -> Source:
    """A run directory (str / Path) or an :class:`hl.Highlight`, checked."""
    from ..config import config_from_dict
    from ..highlighter import Highlight
    from ..mesh import validate_mesh
    from ..run_dir import _read_json, load_run

    if isinstance(source, Highlight):
        hm = source.mesh
        if hm.field is None:
            raise InputError("this highlight has no field to continue from")
        return Source(validate_mesh(hm.V, hm.F, notes=False), hm.p, hm.field, copy.deepcopy(source.config))
    if not isinstance(source, (str, Path)):
        raise InputError(f"refine: source must be a run directory or an hl.Highlight, "
                         f"not {type(source).__name__}")
    run_dir = Path(source)
    hm = load_run(run_dir)
    if not (run_dir / "config.json").is_file():
        raise InputError(f"{run_dir}: not a highlight run directory (no config.json)")
    config = config_from_dict(_read_json(run_dir / "config.json", "run configuration")).validate()
    record = _read_json(run_dir / "run.json", "run record") if (run_dir / "run.json").is_file() else {}
    mesh = _run_mesh(run_dir, hm, record if isinstance(record, dict) else {})
    return Source(mesh, hm.p, hm.field, config, run_dir)


def _run_mesh(run_dir: Path, hm, record: dict):
    """The run's input mesh when it is still there with the same vertices, else its highlight.ply.

    Runs written before PLYs held float64 stored float32 positions there; the
    input file keeps full float64 positions, so a refinement sees exactly the
    geometry the run was fitted on, and records which file it came from.
    """
    from ..mesh import load_mesh, validate_mesh

    original = record.get("mesh")
    if isinstance(original, str) and Path(original).is_file():
        try:
            mesh = load_mesh(original, report=False)  # highlight.ply's geometry: load_run reported its notes
        except InputError:
            mesh = None
        scale = float(np.abs(hm.V).max()) or 1.0
        if (mesh is not None and mesh.V.shape == hm.V.shape and np.array_equal(mesh.F, hm.F)
                and float(np.abs(mesh.V - hm.V).max()) <= 1e-6 * scale):
            return mesh
    return validate_mesh(hm.V, hm.F, source=run_dir / "highlight.ply", notes=False)  # load_run reported them


def _earlier_clicks(field, n_vertices: int) -> dict | None:
    """The clicks recorded in a refined field's metadata (checked: field.json is a file a user can edit)."""
    clicks = field.meta.get("clicks")
    if not clicks:
        return None
    if not isinstance(clicks, dict):
        raise InputError("the source field's recorded clicks are damaged (field.json 'clicks')")
    return {key: check_vertex_ids(clicks.get(key, []), n_vertices, f"recorded {key} clicks")
            for key in ("include", "exclude")}


def _click_start(src: Source, earlier: dict | None, threshold: float) -> np.ndarray | None:
    """(n,) bool: the prediction of the fit the clicks started from; None where a refined source does not say.

    The source's own prediction when this refinement's clicks are the first (or the earlier ones are not
    kept); else what the source field recorded (a field refined by an older version records none).
    """
    if not earlier:
        return src.p >= threshold
    start = src.field.click_start
    return start if start is not None and len(start) == len(src.p) else None


def _choose_guidance(guidance, src: Source, guided: bool = True):
    """(guidance for the guided iterations, or None for the run's CLIP; a label for the records).

    ``guided``: whether there are guided iterations (without, a guidance that cannot be rebuilt
    goes unmentioned: nothing would have used it).
    """
    from .constraint import NoGuidance

    if guidance is not None and not isinstance(guidance, str):
        return guidance, getattr(guidance, "name", type(guidance).__name__)
    choice = guidance or "run"
    if choice not in GUIDANCE_CHOICES:
        raise InputError(f"unknown guidance '{choice}' (choose from {', '.join(GUIDANCE_CHOICES)}, "
                         f"or pass a Guidance object)")
    if choice == "run":
        made_with = src.field.meta.get("guidance", "clip")
        if made_with == "clip":
            return None, "run"
        if made_with == "none":  # a refinement without guidance: nothing was lost
            return NoGuidance(), "none"
        where = src.run_dir if src.run_dir is not None else "this highlight"
        if guided:
            log.warning("%s was fitted with %s guidance, which cannot be rebuilt from its files; its guided "
                        "iterations use the clicks and the hold term alone (guidance 'none'; in Python pass "
                        "guidance= to choose)", where, made_with)
    return NoGuidance(), "none"


def refined_run_dir(run_dir) -> Path:
    """``RUN-refined-1`` beside ``run_dir`` (or ``-2``, ``-3``, ... : the first name not taken)."""
    run_dir = Path(run_dir)
    k = 1
    while run_dir.with_name(f"{run_dir.name}-refined-{k}").exists():
        k += 1
    return run_dir.with_name(f"{run_dir.name}-refined-{k}")


def _check_output(run_dir: Path, src: Source, overwrite: bool) -> None:
    from ..run_dir import prepare_run_dir

    if src.run_dir is not None:
        out, old = run_dir.resolve(), src.run_dir.resolve()
        if out == old or old in out.parents:
            raise InputError(f"{run_dir}: a refinement writes a new run directory; choose one outside the "
                             f"source run {src.run_dir} (it is never modified)")
    if run_dir.is_dir() and not overwrite and any(run_dir.iterdir()):
        raise InputError(f"{run_dir}: run directory is not empty (choose another, or pass --overwrite / "
                         f"overwrite=True to replace it)")
    prepare_run_dir(run_dir, overwrite=overwrite, create=False)


def refine(source, include=(), exclude=(), *, include_points=None, exclude_points=None, iterations: int | None = None,
           guidance=None, run_dir=None, overwrite: bool = False, progress: bool = True, callback=None,
           **options):
    """Continue a highlight from its current field with the clicks, then the run's guidance.

    Parameters
    ----------
    source : str, Path or Highlight
        A finished (or interrupted) run directory, or a result of :func:`hl.highlight` / :func:`hl.refine`.
    include, exclude : sequence of int
        Vertex ids (input vertex order) marked "in" / "out".
    include_points, exclude_points : (k, 3) array_like, optional
        Points in mesh coordinates, snapped to their nearest vertex.
    iterations : int, optional
        Guided iterations (default :attr:`RefineConfig.iterations`), after
        :attr:`RefineConfig.click_iterations` click-only ones.
    guidance : None, 'run', 'none' or Guidance
        What the guided iterations optimise against besides the clicks and the hold term. None / 'run':
        the run's own (CLIP rebuilt from its config: model, prompt, precision); a run fitted with
        another guidance (e.g. TargetGuidance, whose target is not saved) falls back to 'none'
        with a warning. 'none': the clicks and the hold term alone (fast: no CLIP). A Guidance
        object: that one (e.g. the TargetGuidance the run was fitted with).
    run_dir : str or Path, optional
        The new run directory to write (never the source's; see :func:`refined_run_dir`).
    overwrite : bool
        Allow a non-empty ``run_dir``.
    progress : bool or {'bar', 'lines', 'none'}
        Progress display.
    callback : callable(done: int, total: int), optional
        Called after every iteration (click-only and guided: ``total`` counts both, and grows when
        more click-only iterations follow, see :func:`_optimise`).
    **options
        Fields of :class:`RefineConfig`: ``click_iterations``, ``reach``, ``strength``, ``hold``,
        ``click_lr``, ``lr``, ``seed``, ``device``, ``keep_clicks``.

    Returns
    -------
    Highlight
        The refined highlight; ``result.field.meta`` records ``clicks`` (with what each one reached)
        and ``refined_from``.

    Raises
    ------
    InputError
        Vertex ids out of range, a vertex both in and out, malformed points, no clicks, a source
        that is not a run, an output folder that is the source's or not empty.

    Examples
    --------
    >>> result = hl.refine("runs/dog-hat", include=[812, 813], exclude=[40], run_dir="runs/dog-hat-2")  # doctest: +SKIP
    """
    from .. import run_dir as runs
    from ..highlighter import Interrupted
    from ..field_correction import SurfaceCorrection
    from .constraint import ClickConstraint
    from .guard import Guard
    from .neighbourhood import click_targets
    from .session import session

    names = {f.name for f in dataclasses.fields(RefineConfig)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise InputError(f"refine: unknown option(s) {', '.join(unknown)} (known: {', '.join(sorted(names))})")
    if iterations is not None:
        options["iterations"] = iterations
    settings = RefineConfig(**options).validate()
    clock = _Clock()
    src = load_source(source)
    n = src.mesh.n_vertices
    new_in = np.union1d(check_vertex_ids(include, n, "include"),
                        snap_to_vertices(include_points, src.mesh.V, "include points")
                        if include_points is not None else [])
    new_out = np.union1d(check_vertex_ids(exclude, n, "exclude"),
                         snap_to_vertices(exclude_points, src.mesh.V, "exclude points")
                         if exclude_points is not None else [])
    earlier = _earlier_clicks(src.field, n) if settings.keep_clicks else None
    clicks_in, clicks_out = merge_clicks(new_in.astype(np.int64), new_out.astype(np.int64), earlier)
    if clicks_in.size + clicks_out.size == 0:
        raise InputError("nothing to refine: mark at least one vertex in (include) or out (exclude)")
    if run_dir is not None:  # checked before anything heavy loads, written only once it has
        run_dir = Path(run_dir)
        _check_output(run_dir, src, overwrite)
    inner, guidance_label = _choose_guidance(guidance, src, settings.iterations > 0)

    config = src.config
    total = settings.click_iterations + settings.iterations
    config.optim.iterations = total
    config.optim.snapshot_every = total  # the progress figure: the source field and the refined one
    config.optim.lr = settings.lr
    for name, target in (("seed", config.optim), ("device", config)):
        if getattr(settings, name) is not None:
            setattr(target, name, getattr(settings, name))
    clock.lap("load")
    with session(src.mesh, config.validate(), progress) as kept:
        clip_lineage = inner is None  # a CLIP run: refined with CLIP when there are guided iterations
        if clip_lineage:  # (none: CLIP is not even loaded, and the field still records that it is a CLIP run's)
            inner = kept.clip_guidance() if settings.iterations else _no_guidance()
        highlighter = kept.use(inner, config)
        highlighter.desc = "refine"
        if not _same_frame(highlighter.normalizer, src.field.normalizer):
            raise InputError(f"{src.run_dir or 'source'}: its field was fitted in another frame than its mesh "
                             f"(different up axis or geometry); it cannot be continued")
        surface = kept.surface
        clock.lap("prepare")
        start = _click_start(src, earlier, config.threshold)
        targets = click_targets(surface, clicks_in, clicks_out, src.p >= config.threshold, settings.reach, start)
        mlp = copy.deepcopy(src.field.mlp).to(highlighter.device).train()
        earlier_offsets = src.field.correction.query(highlighter.V_unit) if src.field.correction is not None \
            else np.zeros(n, np.float32)  # what earlier refinements corrected on the surface, kept as it is
        constraint = ClickConstraint(highlighter.guidance, mlp, highlighter.V_unit, targets,
                                     settings.strength, settings.hold, seed=config.optim.seed, offsets=earlier_offsets)
        highlighter.guidance = constraint
        clock.lap("spread")
        record = {
            "refined_from": {"run": str(src.run_dir.resolve()) if src.run_dir is not None else None,
                             "iterations_done": src.field.meta.get("iterations"), "guidance": guidance_label},
            "clicks": {"include": clicks_in.tolist(), "exclude": clicks_out.tolist(), "reach": settings.reach,
                       "strength": settings.strength, "hold": settings.hold,
                       "click_iterations": settings.click_iterations, "guided_iterations": settings.iterations,
                       "constrained_vertices": len(targets.vertices), "spreads": targets.spreads},
        }
        if run_dir is not None:
            runs.prepare_run_dir(run_dir, overwrite=overwrite)
            runs.write_run_start(run_dir, highlighter, extra=record)
        clicks = np.concatenate([clicks_in, clicks_out])
        labels = np.concatenate([np.ones(len(clicks_in), bool), np.zeros(len(clicks_out), bool)])
        guard = Guard(mlp, highlighter.V_unit, src.p, targets, clicks, labels, config.threshold, earlier_offsets,
                      constraint.risky)
        state = _optimise(highlighter, constraint, mlp, settings, src.p, callback, guard)
        z, scores = guard.verify(mlp)  # the field kept, everywhere (it may fall back to the source)
        record["clicks"]["guard"] = guard.record()
        click_only = state.planned - settings.iterations
        clock.seconds["click-only"] = sum(h["seconds"] for h in state.history[:click_only])
        clock.seconds["guided"] = sum(h["seconds"] for h in state.history[click_only:])
        moves = guard.reached_moves()
        if moves.any():  # the source network kept: the correction keeps its moves within the reach
            targets = dataclasses.replace(targets, decided=targets.decided | moves)
        added = click_offsets(z, targets, guard.level)
        record["clicks"]["corrected_vertices"] = int(np.count_nonzero(added))
        correction = SurfaceCorrection.from_vertex_offsets(highlighter.V_unit, src.mesh.F, earlier_offsets + added)
        result = highlighter._result(mlp, state, correction, scores)
        result.field.meta.update(record)
        result.field.click_start = start
        if clip_lineage:  # what a later refinement with guided iterations rebuilds
            result.field.meta.update(guidance="clip", clip=config.clip)
        clock.lap("optimise")
        complete = state.iteration == state.planned
        record["clicks"]["click_iterations"] = click_only
        if state.planned != total:  # more click-only iterations than planned (the guard's score)
            config.optim.iterations = highlighter.config.optim.iterations = state.planned
            if run_dir is not None:
                runs.write_config(run_dir, highlighter.config)
        if run_dir is not None:
            runs.write_run(run_dir, result, highlighter, complete=complete)
            clock.lap("write")
            # the clicks as run: click-only iterations actually done, and the guard's checks
            runs.update_run_record(run_dir, seconds=clock.rounded(), clicks=record["clicks"])
        if not complete:
            raise Interrupted(result, None)
    log.info("%s", clock.summary(len(clicks_in) + len(clicks_out), len(targets.vertices), click_only,
                                 settings.iterations))
    return result


def _optimise(highlighter, constraint, mlp, settings: RefineConfig, p_source: np.ndarray, callback, guard=None):
    """Click-only iterations (more while the field scores worse than the best checked), then guided ones.

    Each phase runs in the shared loop (:func:`hl.loop.optimise`: progress, Ctrl-C). With a
    :class:`~hl.refine.guard.Guard`, every :data:`CHECK_EVERY` iterations and at the end of each
    phase the field is checked; when the click-only iterations end on a field that scores worse than the best one
    checked (obeying a click dragged it beyond the click's reach; the hold term pulls it back),
    :data:`EXTRA_CLICK_ITERATIONS` more follow, up to :data:`MAX_CLICK_FACTOR` times
    ``click_iterations`` and until the best is :data:`PATIENCE` iterations old; ``mlp`` ends as the
    best field checked (the source's included). Returns the final training state.
    """
    import torch

    from ..checkpoint import TrainingState
    from ..loop import optimise
    from .click_adam import ClickAdam

    mlp, _, generator = highlighter.new_state(mlp, optimizer=False)
    exact = highlighter.config.optim.field_budget is None
    state = TrainingState(0, [], [])
    renders = constraint.guidance.name != "none"  # without guidance a guided iteration renders for nothing
    click_until = settings.click_iterations
    adam = ClickAdam(mlp.parameters())
    guided_adam = []  # the torch Adam of the guided iterations, made at the first (it carries adam's moments)

    def step():
        click_only = state.iteration < click_until
        if click_only or not renders:  # no rendering, no guidance
            adam.lr = settings.click_lr * min(1.0, (state.iteration + 1) / CLICK_WARMUP) if click_only else settings.lr
            loss, similarity = constraint.click_loss(generator)
            adam.zero_grad()
            loss.backward()
            adam.step()
            return float(loss.detach()), similarity
        if not guided_adam:
            guided_adam.append(adam.to_torch(settings.lr))
        return highlighter.step(mlp, guided_adam[0], generator, exact=exact)

    def after(done: int, overall: int) -> None:
        if guard is not None and done % CHECK_EVERY == 0:
            guard.check(mlp, done)
        if callback is not None:
            callback(done, overall)

    def run(until: int, first: bool, rendering: bool = False) -> bool:
        """Iterate up to ``until``; False when stopped (Ctrl-C)."""
        overall = click_until + settings.iterations
        optimise(step, state, until, highlighter.device, progress=highlighter.progress, desc="refine",
                 # the progress figure shows the source (its probabilities: the field needs no evaluation) and
                 # the result
                 snapshot=(lambda: torch.as_tensor(p_source)) if first else None, snapshot_every=max(until, 1),
                 callback=lambda done, _: after(done, overall), exact_kernels=rendering)
        if guard is not None:
            guard.check(mlp, state.iteration)
        return state.iteration == until

    mlp.train()
    going = run(click_until, True) if click_until else True
    limit = MAX_CLICK_FACTOR * settings.click_iterations
    # more while the latest field scores worse than the best one checked (obeying a click can drag the field
    # beyond its reach for a while; the hold term pulls it back). A click the network does not obey needs no
    # more: the surface correction settles it.
    while going and click_until and click_until < limit and (guard is not None and guard.behind()) \
            and not (guard is not None and guard.stalled(state.iteration, PATIENCE)):
        click_until = min(click_until + EXTRA_CLICK_ITERATIONS, limit)
        going = run(click_until, False)
    if going and settings.iterations:
        run(click_until + settings.iterations, not settings.click_iterations, rendering=renders)
    state.planned = click_until + settings.iterations
    if guard is not None:
        guard.restore(mlp)
    return state


class _Clock:
    """Seconds spent in each phase of a refinement (what ``run.json`` records as ``seconds``)."""

    def __init__(self):
        import time

        self._now = time.perf_counter
        self.start = self.last = self._now()
        self.seconds: dict[str, float] = {}

    def lap(self, phase: str) -> None:
        now = self._now()
        self.seconds[phase] = self.seconds.get(phase, 0.0) + now - self.last
        self.last = now

    def rounded(self) -> dict:
        return {**{k: round(v, 3) for k, v in self.seconds.items()}, "total": round(self._now() - self.start, 3)}

    def summary(self, clicks: int, reached: int, click_only: int, guided: int) -> str:
        s = self.seconds
        guided = f" and {guided} guided ({s.get('guided', 0):.2f} s)" if guided else ""
        from ..mesh import counted

        return (f"refine: {counted(clicks, 'click')} reach{'es' if clicks == 1 else ''} "
                f"{counted(reached, 'vertex', 'vertices')}; "
                f"{click_only} click-only iterations ({s.get('click-only', 0):.2f} s){guided}; "
                f"{self._now() - self.start:.2f} s in all (prepared in {s.get('prepare', 0):.2f} s)")


def _no_guidance():
    from .constraint import NoGuidance

    return NoGuidance()


def _same_frame(a, b) -> bool:
    return a.up == b.up and np.allclose(a.center, b.center, rtol=0, atol=1e-6 / b.scale) and \
        math.isclose(a.scale, b.scale, rel_tol=1e-6)
