"""The optimisation: (mesh, text) -> probability field.

:func:`highlight` is the one-shot function; :class:`Highlighter` holds the
precomputed state (normalised mesh, rasteriser, view bank, anchors, text
embedding) so that the loop does only the differentiable work: field at
the anchors the sampled views see -> gather to pixels -> shade -> guidance
loss -> Adam step.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .anchors import build_anchors
from .checkpoint import CHECKPOINT_FILE, TrainingState, load_checkpoint, save_checkpoint
from .config import HighlightConfig
from .field import FieldMLP, HighlightField, class_scores
from .guidance import ClipGuidance, Guidance
from .highlighted_mesh import HighlightedMesh
from .loop import Interrupted, optimise, progress_mode
from .mesh import Mesh, load_mesh, validate_mesh
from .normalize import Normalizer
from .primary_view import choose_primary_view
from .raster import Rasterizer
from .runtime import resolve_device, use_threads
from .shading import Shader, anchor_values_to_pixels
from .views import ViewBank, make_view

log = logging.getLogger("hl")


@dataclass
class Highlight:
    """The result of a highlight run.

    Attributes
    ----------
    mesh : HighlightedMesh
        Input geometry (input vertex order) with ``p`` and the field.
    config : HighlightConfig
        Fully resolved (primary view filled in).
    history : list of dict
        Per iteration: ``iteration``, ``loss``, ``similarity``, ``seconds``.
    snapshots : list of (int, (n,) float32)
        Probabilities at all vertices at some iterations.
    iterations_done : int
    """

    mesh: HighlightedMesh
    config: HighlightConfig
    history: list = field(default_factory=list)
    snapshots: list = field(default_factory=list)
    iterations_done: int = 0

    @property
    def probabilities(self) -> np.ndarray:
        """(n,) float32 in [0, 1], one per input vertex."""
        return self.mesh.p

    @property
    def field(self) -> HighlightField:
        return self.mesh.field

    @property
    def mask(self) -> np.ndarray:
        """(n,) bool, ``p >= config.threshold``."""
        return self.mesh.p >= self.config.threshold

    def show(self, **options) -> None:
        """Display the highlight in a notebook: :func:`hl.show` (3D view and picture; same options)."""
        from .viewer.notebook import show

        show(self, **options)


def _as_mesh(mesh) -> Mesh:
    if isinstance(mesh, Mesh):
        return mesh
    if isinstance(mesh, HighlightedMesh):  # checked when it was made (its notes were reported then, if ever)
        return validate_mesh(mesh.V, mesh.F, notes=False)
    if isinstance(mesh, (str, Path)):
        return load_mesh(mesh)
    V, F = mesh
    return validate_mesh(V, F)


class Highlighter:
    """Precomputed state for optimising one mesh against one guidance.

    Parameters
    ----------
    mesh : Mesh, HighlightedMesh, path or (V, F)
    config : HighlightConfig
        Validated here; ``config.views.primary_view`` is filled in by
        :meth:`primary_view` when None.
    guidance : Guidance, optional
        Default: :class:`ClipGuidance` with ``config.clip`` and the prompt.
    progress : bool or {'bar', 'lines', 'none'}
        Progress display (see :class:`hl.loop.Progress`); True = 'bar'.
    """

    #: Label of the progress display (a refinement says "refine").
    desc = "highlight"

    def __init__(self, mesh, config: HighlightConfig, guidance: Guidance | None = None, progress=True):
        self.config = copy.deepcopy(config).validate()
        self.mesh = _as_mesh(mesh)
        self.progress = progress_mode(progress)
        self.device = resolve_device(self.config.device)
        self.config.threads = use_threads(self.config.threads)
        self.normalizer = Normalizer.fit(self.mesh.V, self.config.up)
        self.V_unit = self.normalizer.to_unit(self.mesh.V)
        if guidance is None:
            from .clip_model import load_clip

            clip = load_clip(self.config.clip, self.device, self.config.precision)
            guidance = ClipGuidance(clip, self.config.prompt, self.config.augment)
        if isinstance(guidance, ClipGuidance):  # record what CLIP runs as: 'auto' resolved, kept by --resume
            self.config.clip, self.config.precision = guidance.clip.name, guidance.clip.precision
        self.guidance = guidance
        render = self.config.render
        self.rasterizer = Rasterizer(self.V_unit, self.mesh.F, render.backend, render.ambient, render.diffuse)
        self.shader = Shader(render, self.device)
        self.F_device = torch.as_tensor(self.mesh.F, device=self.device)
        self.guidance.prepare(self.shader, self.F_device)
        self.anchors = build_anchors(self.V_unit, self.mesh.F, self.config.optim.field_budget)
        self.anchor_points = torch.as_tensor(self.anchors.points, device=self.device)
        self.bank: ViewBank | None = None

    # -- primary view -------------------------------------------------------------------------

    def primary_view(self) -> tuple[float, float]:
        """The configured primary view, or the ring view the guidance scores highest (gray renders)."""
        def render_gray(ring):
            rendered = [make_view(self.rasterizer, self.anchors, a, self.config.render, self.device) for a in ring]
            return self.shader.compose([torch.zeros(len(v.pixels), device=self.device) for v in rendered], rendered)

        return choose_primary_view(self.config.views, render_gray, self.guidance.score_views)

    # -- one iteration ------------------------------------------------------------------------

    def render_field(self, mlp: FieldMLP, views, exact: bool = False) -> torch.Tensor:
        """Images (B, 3, R, R) of the field on ``views``.

        ``exact=True`` evaluates the field at every anchor (the official
        code's every-vertex evaluation when anchors are vertices).
        """
        if exact:
            union = torch.arange(len(self.anchor_points), device=self.device)
        else:
            union = torch.unique(torch.cat([v.anchors for v in views]))
        values = mlp(self.anchor_points[union])
        pixel_p = anchor_values_to_pixels(views, values, union, len(self.anchor_points))
        return self.shader.compose(pixel_p, views)

    def build_bank(self) -> ViewBank:
        if self.bank is None:
            primary = self.primary_view()
            self.bank = ViewBank(self.rasterizer, self.anchors, primary, self.config.views, self.config.render,
                                 self.config.optim.seed, self.device, progress=self.progress == "bar")
        return self.bank

    def new_state(self, start: FieldMLP | None = None, optimizer: bool = True):
        """Freshly initialised (mlp, optimizer, generator), seeded by ``config.optim.seed``.

        ``start``: optimise this network (in place) instead of a new one, with a fresh Adam
        (how :func:`hl.refine` continues from an existing field). ``optimizer=False``: none (None),
        for a caller that steps the network itself.
        """
        seed = self.config.optim.seed
        torch.manual_seed(seed)
        mlp = FieldMLP(self.config.field.width, self.config.field.depth) if start is None else start
        mlp = mlp.to(self.device)
        optimizer = torch.optim.Adam(mlp.parameters(), lr=self.config.optim.lr, foreach=True) if optimizer else None
        generator = torch.Generator().manual_seed(seed)
        return mlp, optimizer, generator

    def step(self, mlp, optimizer, generator, exact: bool = False) -> tuple[float, float]:
        """One optimisation iteration; returns (loss, similarity)."""
        views = self.bank.draw(generator)
        images = self.render_field(mlp, views, exact=exact)
        loss, similarity = self.guidance.loss(images, views, generator)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return float(loss.detach()), similarity

    # -- the loop ------------------------------------------------------------------------------

    def run(self, run_dir: str | Path | None = None, resume: bool = False, start: FieldMLP | None = None,
            callback=None) -> Highlight:
        """Optimise for ``config.optim.iterations``; checkpoint into ``run_dir`` when given.

        ``start`` continues from that network (see :meth:`new_state`); ``callback(done, total)``,
        when given, is called after each iteration (e.g. a viewer's progress display).

        Raises
        ------
        Interrupted
            On Ctrl-C / SIGTERM, after the current iteration, with the state saved.
        """
        run_dir = Path(run_dir) if run_dir is not None else None
        optim = self.config.optim
        self.build_bank()
        mlp, optimizer, generator = self.new_state(start)
        state = TrainingState(0, [], [])
        checkpoint = run_dir / CHECKPOINT_FILE if run_dir is not None else None
        if resume:
            state = load_checkpoint(checkpoint, mlp, optimizer, generator, n_vertices=self.mesh.n_vertices)
            log.info("resuming at iteration %d of %d", state.iteration, optim.iterations)
        mlp.train()
        exact = optim.field_budget is None
        optimise(lambda: self.step(mlp, optimizer, generator, exact=exact), state, optim.iterations, self.device,
                 save=None if checkpoint is None else lambda: save_checkpoint(checkpoint, mlp, optimizer,
                                                                              generator, state),
                 checkpoint_every=optim.checkpoint_every, snapshot=lambda: self._vertex_values(mlp),
                 snapshot_every=optim.snapshot_every, progress=self.progress, desc=self.desc, callback=callback)
        result = self._result(mlp, state)
        if state.iteration < optim.iterations:
            raise Interrupted(result, checkpoint)
        return result

    def _vertex_values(self, mlp: FieldMLP) -> torch.Tensor:
        """p (n,) float32 at the vertices, on the CPU (a progress snapshot)."""
        scores = class_scores(mlp, torch.as_tensor(self.V_unit, dtype=torch.float32))
        return torch.softmax(scores, dim=-1)[:, 1]

    def _result(self, mlp: FieldMLP, state: TrainingState, correction=None, scores=None) -> Highlight:
        """The highlight of ``mlp`` (plus a refinement's :class:`~hl.field_correction.SurfaceCorrection`).

        ``scores``: the network's class scores (n, 2) at the vertices when already evaluated (a
        refinement's guard has them; :func:`hl.field.class_scores`), so the field is not evaluated twice.
        """
        meta = {"object": self.config.object, "region": self.config.region, "prompt": self.config.prompt,
                "guidance": self.guidance.name, "clip": self.config.clip if self.guidance.name == "clip" else None,
                "iterations": state.iteration}
        field = HighlightField(copy.deepcopy(mlp).eval(), self.normalizer, meta, correction)
        p = np.clip(field.query(self.mesh.V) if scores is None else field.from_scores(scores, self.V_unit), 0.0, 1.0)
        hm = HighlightedMesh(self.mesh.V, self.mesh.F, p, field)
        snapshots = [(it, v.numpy().astype(np.float32)) for it, v in state.snapshots]
        snapshots.append((state.iteration, p))
        return Highlight(hm, self.config, state.history, snapshots, state.iteration)


def highlight(mesh, object: str | None = None, region: str | None = None, config: HighlightConfig | None = None,
              guidance: Guidance | None = None, run_dir: str | Path | None = None, progress=True,
              overwrite: bool = False) -> Highlight:
    """Localise ``region`` on ``mesh`` of ``object``: the 3D Highlighter method.

    Parameters
    ----------
    mesh : Mesh, HighlightedMesh, path, or (V, F)
    object, region : str
        Fill the prompt template ("A 3D render of a gray {object} with highlighted {region}").
    config : HighlightConfig, optional
        Default: the ``paper`` preset. ``object``/``region`` override its fields.
    guidance : Guidance, optional
        Default: CLIP with ``config.clip``. :class:`~hl.guidance.TargetGuidance` for calibration.
    run_dir : path, optional
        Write the run directory (outputs, renders, checkpoints) there.
    progress : bool or {'bar', 'lines', 'none'}
        Progress display (see :class:`hl.loop.Progress`).
    overwrite : bool
        Allow writing into a non-empty ``run_dir``.

    Returns
    -------
    Highlight

    Examples
    --------
    >>> result = hl.highlight("dog.obj", object="dog", region="hat")   # doctest: +SKIP
    >>> result.probabilities.shape, result.mask.mean()                  # doctest: +SKIP
    """
    from .config import preset
    from . import run_dir as runs

    config = copy.deepcopy(config) if config is not None else preset("paper")
    if object is not None:
        config.object = object
    if region is not None:
        config.region = region
    if guidance is not None:  # the prompt only matters to CLIP
        config.object, config.region = config.object or "object", config.region or "region"
    config.validate()
    if run_dir is not None:  # check now, create only once mesh and CLIP loaded: bad input writes nothing
        runs.prepare_run_dir(run_dir, overwrite=overwrite, create=False)
    highlighter = Highlighter(mesh, config, guidance, progress)
    highlighter.build_bank()  # fixes the primary view before the config is recorded
    if run_dir is not None:
        runs.prepare_run_dir(run_dir, overwrite=overwrite)
        runs.write_run_start(run_dir, highlighter)
    try:
        result = highlighter.run(run_dir)
    except Interrupted as stopped:
        if run_dir is not None:
            runs.write_run(run_dir, stopped.result, highlighter, complete=False)
        raise
    if run_dir is not None:
        runs.write_run(run_dir, result, highlighter, complete=True)
    return result


def resume(run_dir: str | Path, progress=True, iterations: int | None = None) -> Highlight:
    """Continue an interrupted run in ``run_dir`` from its checkpoint (same mesh, config and seed)."""
    from . import run_dir as runs

    config, mesh_path = runs.read_run_start(run_dir)
    if iterations is not None:
        config.optim.iterations = iterations
    highlighter = Highlighter(mesh_path, config, None, progress)
    try:
        result = highlighter.run(run_dir, resume=True)
    except Interrupted as stopped:
        runs.write_run(run_dir, stopped.result, highlighter, complete=False)
        raise
    runs.write_run(run_dir, result, highlighter, complete=True)
    return result
