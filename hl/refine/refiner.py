"""Refinement by clicks: continue a highlight from its field with the run's guidance plus the clicks.

:func:`refine` reads a finished (or interrupted) run, starts the field's
network from the run's weights with a fresh Adam (field files hold no
optimiser state), adds :class:`~hl.refine.constraint.ClickConstraint` to the
guidance, optimises for a few hundred iterations and writes a new ordinary
run directory. The source run is only read.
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

log = logging.getLogger("hl")

#: Accepted names for ``refine(guidance=...)``.
GUIDANCE_CHOICES = ("run", "none")


@dataclass
class RefineConfig:
    """Settings of a refinement (the ``**options`` of :func:`refine`)."""

    iterations: int = 200
    """Optimisation steps of the refinement."""
    radius: float = 0.06
    """Geodesic radius of the disk each click constrains, as a share of the mesh's bounding-box
    diagonal (0 = the clicked vertices only). Smaller disks need more clicks to move a part; larger
    ones overshoot at a region's edge (see docs/refine.md for the measurements)."""
    strength: float = 1.0
    """Weight of the click term against the guidance's loss."""
    hold: float = 1.0
    """Weight of the hold term, which keeps the field where it was away from the clicks (squared change
    of the log-odds from the source field's); without it, the quickest way to obey a click is to shift
    the whole field."""
    lr: float = 1e-4
    """Adam learning rate (the paper's). A fresh Adam at a higher rate, such as a TargetGuidance fit's
    2e-3, overshoots: the clicked vertices swing back and forth across the threshold."""
    seed: int | None = None
    """Seed of the view sampling; None = the run's own."""
    device: str | None = None
    """'auto', 'cpu', 'cuda', 'cuda:N'; None = the run's own setting."""
    keep_clicks: bool = True
    """Keep the clicks of the refinement(s) that made the source (recorded in its field), so that
    refining a refined run never undoes earlier corrections."""

    def validate(self) -> "RefineConfig":
        checks = [
            (isinstance(self.iterations, int) and not isinstance(self.iterations, bool) and self.iterations >= 1,
             "iterations must be an integer >= 1"),
            (_number(self.radius) and 0 <= self.radius <= 1, "radius must lie in [0, 1] (share of the diagonal)"),
            (_number(self.strength) and self.strength > 0, "strength must be > 0"),
            (_number(self.hold) and self.hold >= 0, "hold must be >= 0"),
            (_number(self.lr) and self.lr > 0, "learning rate must be > 0"),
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
        return Source(validate_mesh(hm.V, hm.F), hm.p, hm.field, copy.deepcopy(source.config))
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
            mesh = load_mesh(original)
        except InputError:
            mesh = None
        scale = float(np.abs(hm.V).max()) or 1.0
        if (mesh is not None and mesh.V.shape == hm.V.shape and np.array_equal(mesh.F, hm.F)
                and float(np.abs(mesh.V - hm.V).max()) <= 1e-6 * scale):
            return mesh
    return validate_mesh(hm.V, hm.F, source=run_dir / "highlight.ply")


def _earlier_clicks(field, n_vertices: int) -> dict | None:
    """The clicks recorded in a refined field's metadata (checked: field.json is a file a user can edit)."""
    clicks = field.meta.get("clicks")
    if not clicks:
        return None
    if not isinstance(clicks, dict):
        raise InputError("the source field's recorded clicks are damaged (field.json 'clicks')")
    return {key: check_vertex_ids(clicks.get(key, []), n_vertices, f"recorded {key} clicks")
            for key in ("include", "exclude")}


def _choose_guidance(guidance, src: Source):
    """(guidance to pass to the Highlighter, or None for the run's CLIP; a label for the records)."""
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
        log.warning("%s was fitted with %s guidance, which cannot be rebuilt from its files; refining with "
                    "the clicks and the hold term alone (guidance 'none'; in Python pass guidance= to choose)",
                    where, made_with)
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


def refine(source, include=(), exclude=(), *, include_points=None, exclude_points=None, iterations: int = 200,
           guidance=None, run_dir=None, overwrite: bool = False, progress: bool = True, callback=None,
           **options):
    """Continue a highlight from its current field with the run's guidance plus clicks.

    Parameters
    ----------
    source : str, Path or Highlight
        A finished (or interrupted) run directory, or a result of :func:`hl.highlight` / :func:`hl.refine`.
    include, exclude : sequence of int
        Vertex ids (input vertex order) marked "in" / "out".
    include_points, exclude_points : (k, 3) array_like, optional
        Points in mesh coordinates, snapped to their nearest vertex.
    iterations : int
        Optimisation steps of the refinement.
    guidance : None, 'run', 'none' or Guidance
        What the field is optimised against besides the clicks and the hold term. None / 'run':
        the run's own (CLIP rebuilt from its config: model, prompt, precision); a run fitted with
        another guidance (e.g. TargetGuidance, whose target is not saved) falls back to 'none'
        with a warning. 'none': the clicks and the hold term alone (fast: no CLIP). A Guidance
        object: that one (e.g. the TargetGuidance the run was fitted with).
    run_dir : str or Path, optional
        The new run directory to write (never the source's; see :func:`refined_run_dir`).
    overwrite : bool
        Allow a non-empty ``run_dir``.
    progress : bool
        Progress bars.
    callback : callable(done: int, total: int), optional
        Called after every iteration.
    **options
        Fields of :class:`RefineConfig`: ``radius``, ``strength``, ``hold``, ``lr``, ``seed``,
        ``device``, ``keep_clicks``.

    Returns
    -------
    Highlight
        The refined highlight; ``result.field.meta`` records ``clicks`` and ``refined_from``.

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
    from ..highlighter import Highlighter, Interrupted
    from .constraint import ClickConstraint
    from .neighbourhood import click_targets

    names = {f.name for f in dataclasses.fields(RefineConfig)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise InputError(f"refine: unknown option(s) {', '.join(unknown)} (known: {', '.join(sorted(names))})")
    settings = RefineConfig(iterations=iterations, **options).validate()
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
    inner, guidance_label = _choose_guidance(guidance, src)

    config = src.config
    config.optim.iterations = settings.iterations
    config.optim.snapshot_every = 0
    config.optim.lr = settings.lr
    for name, target in (("seed", config.optim), ("device", config)):
        if getattr(settings, name) is not None:
            setattr(target, name, getattr(settings, name))
    highlighter = Highlighter(src.mesh, config, inner, progress)
    highlighter.desc = "refine"
    if not _same_frame(highlighter.normalizer, src.field.normalizer):
        raise InputError(f"{src.run_dir or 'source'}: its field was fitted in another frame than its mesh "
                         f"(different up axis or geometry); it cannot be continued")
    targets = click_targets(src.mesh.V, src.mesh.F, clicks_in, clicks_out, settings.radius)
    mlp = copy.deepcopy(src.field.mlp).to(highlighter.device).train()
    highlighter.guidance = ClickConstraint(highlighter.guidance, mlp, highlighter.V_unit, targets,
                                           settings.strength, settings.hold)
    record = {
        "refined_from": {"run": str(src.run_dir.resolve()) if src.run_dir is not None else None,
                         "iterations_done": src.field.meta.get("iterations"), "guidance": guidance_label},
        "clicks": {"include": clicks_in.tolist(), "exclude": clicks_out.tolist(), "radius": settings.radius,
                   "strength": settings.strength, "hold": settings.hold,
                   "constrained_vertices": int(len(targets.vertices))},
    }
    highlighter.build_bank()
    if run_dir is not None:
        runs.prepare_run_dir(run_dir, overwrite=overwrite)
        runs.write_run_start(run_dir, highlighter, extra=record)
    try:
        result = highlighter.run(run_dir, start=mlp, callback=callback)
    except Interrupted as stopped:
        stopped.result.field.meta.update(record)
        if run_dir is not None:
            runs.write_run(run_dir, stopped.result, highlighter, complete=False)
        raise
    result.field.meta.update(record)
    if run_dir is not None:
        runs.write_run(run_dir, result, highlighter, complete=True)
    _report_disobeyed(result, clicks_in, clicks_out)
    return result


def _same_frame(a, b) -> bool:
    return a.up == b.up and np.allclose(a.center, b.center, rtol=0, atol=1e-6 / b.scale) and \
        math.isclose(a.scale, b.scale, rel_tol=1e-6)


def _report_disobeyed(result, include: np.ndarray, exclude: np.ndarray) -> None:
    """Warn when a clicked vertex is still on the wrong side of the threshold."""
    p, threshold = result.probabilities, result.config.threshold
    wrong = int((p[include] < threshold).sum() + (p[exclude] >= threshold).sum())
    if wrong:
        log.warning("%d of %d clicked vertices are still on the wrong side of p = %g after %d iterations; "
                    "refine again (more iterations or a higher strength)", wrong, len(include) + len(exclude),
                    threshold, result.iterations_done)
