"""The optimisation: (mesh, text) -> style field (colour + displacement), Text2Mesh's method.

:func:`stylize` is the one-shot function and :func:`resume` continues an
interrupted run; :class:`Stylizer` holds the precomputed state (normalised
mesh, vertex normals, anchors, renderer, guidance) so that each iteration
does only this:

1. set the learning rate from the iteration count (x ``lr_decay`` every
   ``decay_every`` iterations: no scheduler state to checkpoint);
2. draw ``n_views`` views around the primary view (the loop's generator);
3. evaluate the field at the anchors and interpolate to the vertices
   (exact at the vertices on meshes up to ``field_budget`` vertices), blend
   with MESH's own look where the region says so;
4. rebuild the ray-casting scene of the displaced mesh when due, ray cast the
   views, shade the coloured and the gray renders in torch
   (:mod:`hl.stylize.render`);
5. guidance loss, backward, Adam step.

The loop itself is :func:`hl.loop.optimise` (progress bar|lines|none,
checkpoints, snapshots, Ctrl-C), shared with the highlighter.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..anchors import build_anchors
from ..checkpoint import CHECKPOINT_FILE, TrainingState, load_checkpoint, save_checkpoint
from ..errors import InputError
from ..loop import Interrupted, optimise, progress_mode
from ..mesh import Mesh
from ..normalize import Normalizer
from ..primary_view import choose_primary_view
from ..runtime import resolve_device, use_threads
from .config import StyleConfig, auto_raster_every
from .field import StyleField, StyleMLP
from .render import DisplacedRenderer, vertex_normals
from .within import input_colors, region_weights

log = logging.getLogger("hl")

#: Name of the extra checkpoint tensor that holds the displacement of the current ray-casting scene.
SCENE_KEY = "scene_displacement"


@dataclass
class Stylization:
    """The result of a stylize run.

    Attributes
    ----------
    mesh : Mesh
        The input (vertex order = its file's).
    colors : (n, 3) float32 in [0, 1]
        Final colour per vertex (blended with the input's look outside a region).
    displacement : (n,) float32
        Final displacement per vertex along ``normals``, in mesh units.
    normals : (n, 3) float64
        The input's unit vertex normals (area-weighted), the direction of the displacement.
    field : StyleField
        The raw style field (before any blending), queryable anywhere.
    config : StyleConfig
        Fully resolved (primary view, precision and threads filled in).
    weights : (n,) float32 or None
        The region's blend weight per vertex (None: the whole mesh).
    history : list of dict
        Per iteration: ``iteration``, ``loss``, ``similarity``, ``seconds``.
    snapshots : list of (int, (n, 4) float32)
        Colour and displacement (unit frame) at all vertices at some iterations.
    iterations_done : int
    """

    mesh: Mesh
    colors: np.ndarray
    displacement: np.ndarray
    normals: np.ndarray
    field: StyleField
    config: StyleConfig
    weights: np.ndarray | None = None
    history: list = field(default_factory=list)
    snapshots: list = field(default_factory=list)
    iterations_done: int = 0

    @property
    def V(self) -> np.ndarray:
        """The styled vertices (n, 3) float64: ``V + displacement * normals``, input vertex order."""
        return self.mesh.V + self.displacement.astype(np.float64)[:, None] * self.normals

    @property
    def F(self) -> np.ndarray:
        """The input's faces (m, 3) int64."""
        return self.mesh.F

    @property
    def color_bytes(self) -> np.ndarray:
        """Colours as (n, 4) uint8 RGBA (what mesh files hold)."""
        rgb = np.round(np.clip(self.colors, 0, 1) * 255)
        return np.concatenate([rgb, np.full((len(rgb), 1), 255)], axis=1).astype(np.uint8)


def as_mesh(mesh) -> Mesh:
    """A validated :class:`Mesh` from a Mesh, HighlightedMesh, path or (V, F)."""
    from ..highlighter import _as_mesh

    return _as_mesh(mesh)


class Stylizer:
    """Precomputed state for optimising one mesh's style against one guidance.

    Parameters
    ----------
    mesh : Mesh, HighlightedMesh, path or (V, F)
    config : StyleConfig
        Validated here; ``config.views.primary_view`` is filled in by :meth:`primary_view` when None.
    guidance : StyleGuidance, optional
        Default: :class:`~hl.stylize.guidance.StyleClipGuidance` with ``config.clip`` and the prompt.
    progress : bool or {'bar', 'lines', 'none'}
    within : (n,) float32 in [0, 1], optional
        The region's p; blended per ``config.within`` ('soft' by p, 'mask' by ``p >= threshold``).
    base_colors : (n, 3) float in [0, 1], optional
        The look outside the region (default: MESH's own vertex colours, else hl's gray).
    """

    desc = "stylize"

    def __init__(self, mesh, config: StyleConfig, guidance=None, progress=True, within=None, base_colors=None):
        self.config = copy.deepcopy(config).validate()
        self.mesh = as_mesh(mesh)
        self.progress = progress_mode(progress)
        self.device = resolve_device(self.config.device)
        self.config.threads = use_threads(self.config.threads)
        if self.config.render.raster_every == 0:  # automatic: resolved here, so the run records the number
            self.config.render.raster_every = auto_raster_every(self.mesh.n_faces)
        n = self.mesh.n_vertices
        if within is None and self.config.within.mode != "whole":
            raise InputError(f"within mode '{self.config.within.mode}' needs a region (within=...)")
        if within is not None and self.config.within.mode == "whole":
            self.config.within.mode = "soft"
        self.within = None if within is None else np.asarray(within, np.float32)
        if self.within is not None and self.within.shape != (n,):
            raise InputError(f"the region has {len(self.within)} values for a mesh of {n} vertices")
        self.weights = region_weights(self.within, self.config.within.mode, self.config.within.threshold)
        if base_colors is None:
            base_colors, what = input_colors(self.mesh) if self.weights is not None else (None, "")
            if self.weights is not None:
                log.info("outside the region the mesh keeps %s", what)
        self.base_colors = None if base_colors is None else np.asarray(base_colors, np.float32)

        self.normalizer = Normalizer.fit(self.mesh.V, self.config.up)
        self.V_unit = self.normalizer.to_unit(self.mesh.V)
        self.normals = vertex_normals(self.mesh.V, self.mesh.F)
        self.renderer = DisplacedRenderer(self.V_unit, self.mesh.F, vertex_normals(self.V_unit, self.mesh.F),
                                          self.config.render, self.device)
        self.anchors = build_anchors(self.V_unit, self.mesh.F, self.config.optim.field_budget)
        self.anchor_points = torch.as_tensor(self.anchors.points, device=self.device)
        self.read_index = self.read_weight = None
        if not self.anchors.exact:
            index, weight = self.anchors.point_weights(self.V_unit.astype(np.float32))
            self.read_index = torch.as_tensor(index, device=self.device)
            self.read_weight = torch.as_tensor(weight, device=self.device)
        self.weights_t, self.base_t = (None if a is None else torch.as_tensor(a, dtype=torch.float32,
                                                                              device=self.device)
                                       for a in (self.weights, self.base_colors))

        if guidance is None:
            from ..clip_model import load_clip
            from .guidance import StyleClipGuidance

            clip = load_clip(self.config.clip, self.device, self.config.precision)
            guidance = StyleClipGuidance(clip, self.config.prompt, self.config.augment)
        if getattr(guidance, "name", None) == "clip" and hasattr(guidance, "clip"):
            self.config.clip, self.config.precision = guidance.clip.name, guidance.clip.precision
        self.guidance = guidance
        self.guidance.prepare(self)

    # -- per-vertex values ---------------------------------------------------------------------

    def blend(self, colors: torch.Tensor, displacement: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The field's colours (n, 3) and displacements (n,) blended with MESH's look by the region."""
        if self.weights_t is None:
            return colors, displacement
        w = self.weights_t
        return w[:, None] * colors + (1 - w[:, None]) * self.base_t, w * displacement

    def vertex_values(self, mlp: StyleMLP) -> tuple[torch.Tensor, torch.Tensor]:
        """Blended colours (n, 3) and displacements (n,) (unit frame) at every vertex, differentiable.

        The field is evaluated at the anchors only; with approximate anchors
        each vertex reads its nearest ones with Gaussian weights.
        """
        colors, displacement = mlp(self.anchor_points)
        if self.read_index is not None:
            n, a = self.read_index.shape
            flat = self.read_index.reshape(-1)
            colors = (colors.index_select(0, flat).view(n, a, 3) * self.read_weight[:, :, None]).sum(dim=1)
            displacement = (displacement.index_select(0, flat).view(n, a) * self.read_weight).sum(dim=1)
        return self.blend(colors, displacement)

    def initial_colors(self) -> torch.Tensor:
        """What the first iteration shows: the untrained field's gray, blended with MESH's look."""
        gray = torch.full((self.mesh.n_vertices, 3), 0.5, device=self.device)
        return self.blend(gray, torch.zeros(self.mesh.n_vertices, device=self.device))[0]

    # -- primary view ---------------------------------------------------------------------------

    def primary_view(self) -> tuple[float, float]:
        """The configured primary view, or the ring view the guidance scores highest (the mesh as the loop
        first renders it, undisplaced)."""
        def render(ring):
            zero = torch.zeros(self.mesh.n_vertices, device=self.device)
            self.renderer.build_scene(zero.cpu().numpy())
            colored, _ = self.renderer.images(self.renderer.cast(ring), zero, self.initial_colors(), gray=False)
            return colored

        return choose_primary_view(self.config.views, render, self.guidance.score_views)

    # -- one iteration --------------------------------------------------------------------------

    def new_state(self):
        """Freshly initialised (mlp, optimizer, generator), seeded by ``config.optim.seed``."""
        seed = self.config.optim.seed
        torch.manual_seed(seed)
        f = self.config.field
        mlp = StyleMLP(f.width, f.depth, f.branch_depth, f.n_frequencies, f.sigma, f.max_displacement).to(self.device)
        optimizer = torch.optim.Adam(mlp.parameters(), lr=self.config.optim.lr, foreach=True)
        generator = torch.Generator().manual_seed(seed)
        return mlp, optimizer, generator

    def learning_rate(self, iteration: int) -> float:
        """Adam's rate before iteration ``iteration`` (0-based): ``lr * lr_decay ** (iteration // decay_every)``."""
        o = self.config.optim
        return o.lr * o.lr_decay ** (iteration // o.decay_every)

    def draw_views(self, generator: torch.Generator) -> np.ndarray:
        """(n_views, 2) float64 (azimuth, elevation) ~ N(primary view, std), from the loop's generator."""
        v = self.config.views
        n, (azim0, elev0) = v.n_views, v.primary_view
        azim = torch.randn(n, generator=generator, dtype=torch.float64) * v.azim_std + azim0
        elev = torch.randn(n, generator=generator, dtype=torch.float64) * v.elev_std + elev0
        return np.stack([azim.numpy(), elev.numpy()], axis=1)

    def render(self, mlp: StyleMLP, angles, rebuild: bool):
        """Coloured and gray renders (B, 3, R, R) (or None where the guidance needs none) and the hits."""
        colors, displacement = self.vertex_values(mlp)
        if rebuild or self.renderer.scene_displacement is None:
            self.renderer.build_scene(displacement.detach().cpu().numpy())
        hits = self.renderer.cast(angles)
        colored, gray = self.renderer.images(hits, displacement, colors if self.guidance.needs_colored else None,
                                             self.guidance.needs_gray, getattr(self.guidance, "decouple", False))
        return colored, gray, hits

    def step(self, mlp: StyleMLP, optimizer, generator: torch.Generator, iteration: int) -> tuple[float, float]:
        """Iteration ``iteration`` (0-based); returns (loss, similarity)."""
        for group in optimizer.param_groups:
            group["lr"] = self.learning_rate(iteration)
        angles = self.draw_views(generator)
        colored, gray, hits = self.render(mlp, angles, iteration % self.config.render.raster_every == 0)
        loss, similarity = self.guidance.loss(colored, gray, hits, generator)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return float(loss.detach()), similarity

    # -- the loop --------------------------------------------------------------------------------

    def run(self, run_dir: str | Path | None = None, resume: bool = False, callback=None) -> Stylization:
        """Optimise for ``config.optim.iterations``; checkpoint into ``run_dir`` when given.

        Raises
        ------
        Interrupted
            On Ctrl-C / SIGTERM, after the current iteration, with the state saved.
        """
        run_dir = Path(run_dir) if run_dir is not None else None
        optim, every = self.config.optim, self.config.render.raster_every
        self.primary_view()
        mlp, optimizer, generator = self.new_state()
        state = TrainingState(0, [], [])
        checkpoint = run_dir / CHECKPOINT_FILE if run_dir is not None else None
        n = self.mesh.n_vertices
        if resume:
            state = load_checkpoint(checkpoint, mlp, optimizer, generator, n_vertices=n, snapshot_shape=(4,),
                                    extra={SCENE_KEY: (n,)} if every > 1 else None)
            if every > 1:  # continue with the scene the uninterrupted run would have at this iteration
                self.renderer.build_scene(state.extra[SCENE_KEY].numpy())
            log.info("resuming at iteration %d of %d", state.iteration, optim.iterations)
        mlp.train()

        def save():
            if every > 1 and self.renderer.scene_displacement is not None:
                state.extra[SCENE_KEY] = torch.from_numpy(self.renderer.scene_displacement)
            save_checkpoint(checkpoint, mlp, optimizer, generator, state)

        optimise(lambda: self.step(mlp, optimizer, generator, state.iteration), state, optim.iterations, self.device,
                 save=None if checkpoint is None else save, checkpoint_every=optim.checkpoint_every,
                 snapshot=lambda: self._snapshot(mlp), snapshot_every=optim.snapshot_every, progress=self.progress,
                 desc=self.desc, callback=callback)
        result = self._result(mlp, state)
        if state.iteration < optim.iterations:
            raise Interrupted(result, checkpoint)
        return result

    def _snapshot(self, mlp: StyleMLP) -> torch.Tensor:
        """(n, 4) float32 on CPU: blended colours and displacement (unit frame), as the loop sees them."""
        with torch.no_grad():
            colors, displacement = self.vertex_values(mlp)
        return torch.cat([colors, displacement[:, None]], dim=1).cpu()

    def _result(self, mlp: StyleMLP, state: TrainingState) -> Stylization:
        """Query the field exactly at every vertex and blend: the final outputs."""
        guidance = getattr(self.guidance, "name", "custom")
        meta = {"prompt": self.config.prompt, "guidance": guidance, "clip": self.config.clip if guidance == "clip"
                else None, "iterations": state.iteration, "within": self.config.within.mode}
        style_field = StyleField(copy.deepcopy(mlp).eval(), self.normalizer, meta)
        colors, displacement = style_field.query(self.mesh.V)
        if self.weights is not None:
            w = self.weights
            colors = (w[:, None] * colors + (1 - w[:, None]) * self.base_colors).astype(np.float32)
            displacement = (w * displacement).astype(np.float32)
        snapshots = [(it, v.numpy().astype(np.float32)) for it, v in state.snapshots]
        final = np.concatenate([colors, (displacement * self.normalizer.scale)[:, None]], axis=1).astype(np.float32)
        snapshots.append((state.iteration, final))
        return Stylization(self.mesh, np.clip(colors, 0, 1).astype(np.float32), displacement.astype(np.float32),
                           self.normals, style_field, self.config, self.weights, state.history, snapshots,
                           state.iteration)


def stylize(mesh, prompt: str | None = None, within=None, config: StyleConfig | None = None, guidance=None,
            run_dir: str | Path | None = None, progress=True, overwrite: bool = False, base_colors=None,
            extra_formats=(), record: dict | None = None, callback=None) -> Stylization:
    """Stylize ``mesh`` to match ``prompt``: Text2Mesh's method (colour + displacement along the normal).

    Parameters
    ----------
    mesh : Mesh, HighlightedMesh, path, or (V, F)
    prompt : str
        E.g. "a shoe made of cactus"; overrides ``config.prompt``.
    within : optional
        Stylize only a region: a highlight run directory of the same mesh, a
        probabilities .npy, an (n,) array in [0, 1], a HighlightedMesh or a
        Highlight. Blended by p (``config.within.mode = 'soft'``, the default)
        or by ``p >= config.within.threshold`` (``'mask'``).
    config : StyleConfig, optional
        Default: the ``paper`` preset.
    guidance : StyleGuidance, optional
        Default: CLIP with ``config.clip``; :class:`~hl.stylize.guidance.StyleTargetGuidance`
        for calibration without weights.
    run_dir : path, optional
        Write the run directory (``styled.ply``, ``colors.npy``, ``displacement.npy``,
        ``style_field.*``, renders, log, checkpoints) there.
    progress : bool or {'bar', 'lines', 'none'}
    overwrite : bool
        Allow writing into a non-empty ``run_dir``.
    base_colors : (n, 3) float, optional
        The look outside the region (default: MESH's vertex colours, else gray).
    extra_formats : iterable of {'glb', 'obj'}
        Also write ``styled.glb`` / ``styled.obj``.
    record : dict, optional
        Added to ``run.json`` (e.g. the highlight run that made the region).
    callback : callable(done, total), optional
        Called after each iteration (e.g. a progress display of another program).

    Returns
    -------
    Stylization

    Raises
    ------
    Interrupted
        On Ctrl-C / SIGTERM, after the current iteration; ``run_dir`` then holds the outputs so far
        and a checkpoint that :func:`resume` continues from.

    Examples
    --------
    >>> result = hl.stylize("shoe.obj", prompt="a shoe made of cactus", run_dir="runs/shoe")  # doctest: +SKIP
    >>> result.colors.shape, result.displacement.shape, result.V.shape                        # doctest: +SKIP
    """
    from . import outputs
    from .config import style_preset
    from .within import resolve_within

    config = copy.deepcopy(config) if config is not None else style_preset("paper")
    if prompt is not None:
        config.prompt = prompt
    if guidance is not None and not config.prompt.strip():  # the prompt only matters to CLIP
        config.prompt = f"{getattr(guidance, 'name', 'custom')} guidance"
    config.validate()
    extra_formats = outputs.check_formats(extra_formats)
    if run_dir is not None:  # check now, create only once everything loaded: bad input writes nothing
        outputs.prepare(run_dir, overwrite=overwrite, create=False)
    mesh = as_mesh(mesh)
    p, source = resolve_within(within, mesh)
    if p is not None:
        config.within.source = config.within.source or source
        if config.within.mode == "whole":
            config.within.mode = "soft"
    stylizer = Stylizer(mesh, config, guidance, progress, within=p, base_colors=base_colors)
    stylizer.primary_view()  # fixes the primary view before the config is recorded
    if run_dir is not None:
        outputs.prepare(run_dir, overwrite=overwrite)
        outputs.write_start(run_dir, stylizer, p, extra_formats, record)
    try:
        result = stylizer.run(run_dir, callback=callback)
    except Interrupted as stopped:
        if run_dir is not None:
            outputs.write_outputs(run_dir, stopped.result, stylizer, complete=False)
        raise
    if run_dir is not None:
        outputs.write_outputs(run_dir, result, stylizer, complete=True)
    return result


def resume(run_dir: str | Path, progress=True, iterations: int | None = None, guidance=None) -> Stylization:
    """Continue an interrupted stylize run in ``run_dir`` from its checkpoint (same mesh, config, region, seed).

    ``guidance``: the run's own CLIP by default; a run made with another
    guidance (e.g. :class:`~hl.stylize.guidance.StyleTargetGuidance`) needs it passed again.
    """
    from . import outputs

    config, mesh_path, p, record = outputs.read_start(run_dir)
    if record.get("guidance", "clip") != "clip" and guidance is None:
        raise InputError(f"{run_dir}: this run was guided by '{record.get('guidance')}', not CLIP; resume it from "
                         f"Python with hl.stylize.resume(run_dir, guidance=...)")
    if iterations is not None:
        config.optim.iterations = iterations
        config.validate()
    stylizer = Stylizer(mesh_path, config, guidance, progress, within=p)
    try:
        result = stylizer.run(run_dir, resume=True)
    except Interrupted as stopped:
        outputs.write_outputs(run_dir, stopped.result, stylizer, complete=False)
        raise
    outputs.write_outputs(run_dir, result, stylizer, complete=True)
    return result
