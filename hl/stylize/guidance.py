"""What a style field is optimised against.

A style guidance turns one iteration's renders (coloured, and gray renders
of the displaced geometry) into a loss.

:class:`StyleClipGuidance` is Text2Mesh's loss (Michel et al., CVPR 2022):
``n_full`` full-image augmentations (random perspective) of the coloured
renders, ``n_local`` local crops (random resized crop at 10 % of the area,
then random perspective) of the coloured renders and ``n_geometry`` local
crops of the gray renders (its "geoloss"); for each of these terms, the CLIP
embeddings of the views are averaged and the loss adds minus the cosine
with the prompt's embedding. All terms go through CLIP as one batch
(9 x 5 = 45 images with the paper preset).

:class:`StyleTargetGuidance` instead renders a known style (per-vertex
colours and displacement) through the same cameras and uses an image-space
loss, with no CLIP and no weights: it proves that field + renderer + views +
optimiser recover a style from 2D images (the calibration of
``benchmarks/bench_stylize.py`` and the tests).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np
import torch

from ..augment import random_perspective, random_resized_crops
from ..guidance import ClipGuidance
from .config import StyleAugmentConfig

if TYPE_CHECKING:
    from ..clip_model import ClipModel
    from .render import ViewHits
    from .stylizer import Stylizer


class StyleGuidance(Protocol):
    """Interface of a style guidance; ``prepare`` is called once before the loop."""

    name: str
    needs_colored: bool
    needs_gray: bool

    def prepare(self, stylizer: "Stylizer") -> None: ...

    def loss(self, colored: torch.Tensor | None, gray: torch.Tensor | None, hits: list["ViewHits"],
             generator: torch.Generator) -> tuple[torch.Tensor, float]:
        """(loss to minimise, similarity to log) for renders (B, 3, R, R) of the views ``hits``."""
        ...

    def score_views(self, images: torch.Tensor) -> np.ndarray | None:
        """Per-view score (B,) for primary-view selection, or None without a preference."""
        ...


class StyleClipGuidance(ClipGuidance):
    """Text2Mesh's CLIP loss for one prompt (module docstring).

    Parameters
    ----------
    clip : ClipModel
    prompt : str
        Used as CLIP's text as it is.
    augment : StyleAugmentConfig
    """

    name = "clip"

    def __init__(self, clip: "ClipModel", prompt: str, augment: StyleAugmentConfig):
        super().__init__(clip, prompt, augment)
        self.needs_colored = augment.n_full + augment.n_local > 0
        self.needs_gray = augment.n_geometry > 0

    def prepare(self, stylizer) -> None:
        pass

    def augmented(self, colored: torch.Tensor | None, gray: torch.Tensor | None,
                  generator: torch.Generator) -> torch.Tensor:
        """The images CLIP sees, term-major: (T * B, 3, R, R), T = n_full + n_local + n_geometry."""
        a = self.augment
        terms = []
        for _ in range(a.n_full):
            terms.append(random_perspective(colored, a, generator))
        for source, count in ((colored, a.n_local), (gray, a.n_geometry)):
            for _ in range(count):
                crops = random_resized_crops(source, (a.crop_scale, a.crop_scale), a.crop_ratio, generator)
                terms.append(random_perspective(crops, a, generator))
        return torch.cat(terms)

    def loss(self, colored, gray, hits, generator):
        images = self.augmented(colored, gray, generator)
        b = len(hits)
        emb = self._embed(images)
        mean = emb.view(-1, b, emb.shape[-1]).mean(dim=1)  # (T, D): one view-averaged embedding per term
        cosines = (mean / mean.norm(dim=1, keepdim=True)) @ self.text
        return -cosines.sum(), float(cosines.detach().mean())


class StyleTargetGuidance:
    """Fit the style field to a known style through the renderer (no CLIP).

    Parameters
    ----------
    colors : (n, 3) array_like of float in [0, 1]
        Target colour per vertex of the mesh being stylized.
    displacement : (n,) array_like of float, optional
        Target displacement along the vertex normal, in mesh units (default 0).
    positions : (n, 3) array_like of float, optional
        Or the target's displaced vertices (a styled mesh with the input's
        vertices); the displacement is then their offset along the normal.
    decouple : bool
        The coloured term's gradient reaches the colours only, the gray
        term's the displacement (default). Coupled, the colour term also
        pulls the relief to darken or brighten pixels whose colour is not
        yet right (the albedo / shading ambiguity), which early in a fit
        moves the displacement away from the target.
    same_face : bool
        Compare only the pixels where the fit and the target see the same
        face (default False: every pixel both cover). Where they see
        different faces (occlusion edges, thin parts) the difference is
        not one that the differentiated shading can remove.
    geometry_weight : float
        Weight of the gray (relief) term against the coloured term
        (default 1). The two terms share the field's trunk; the relief's
        signal, a shading change of a few percent, is otherwise small
        beside the colours'.

    The loss is the mean squared difference of the coloured renders plus
    that of the gray renders, on the pixels where both the fit and the
    target see the mesh: silhouettes are not differentiated (see
    :mod:`hl.stylize.render`), and a pixel that only the fit covers would
    otherwise pull its colour and relief towards the white background
    without end.

    Examples
    --------
    >>> guidance = hl.StyleTargetGuidance(colors, displacement)           # doctest: +SKIP
    >>> result = hl.stylize(mesh, prompt="target", guidance=guidance)      # doctest: +SKIP
    """

    name = "target"
    needs_colored = True
    needs_gray = True

    def __init__(self, colors, displacement=None, positions=None, decouple: bool = True, same_face: bool = False,
                 geometry_weight: float = 1.0):
        from ..errors import InputError

        self.decouple = bool(decouple)
        self.same_face = bool(same_face)
        self.geometry_weight = float(geometry_weight)
        if not (np.isfinite(self.geometry_weight) and self.geometry_weight >= 0):
            raise InputError("the geometry weight must be a finite number >= 0")
        self.target_colors = np.asarray(colors, dtype=np.float32)
        if self.target_colors.ndim != 2 or self.target_colors.shape[1] != 3 or not np.all(
                np.isfinite(self.target_colors)) or self.target_colors.min() < 0 or self.target_colors.max() > 1:
            raise InputError("target colours must be (n, 3) values in [0, 1]")
        if displacement is not None and positions is not None:
            raise InputError("give the target displacement or the target positions, not both")
        self.target_displacement = None if displacement is None else np.asarray(displacement, np.float64)
        self.target_positions = None if positions is None else np.asarray(positions, np.float64)
        self.renderer = None

    def prepare(self, stylizer) -> None:
        from ..errors import InputError
        from .render import DisplacedRenderer

        n = stylizer.mesh.n_vertices
        if len(self.target_colors) != n:
            raise InputError(f"target colours have {len(self.target_colors)} rows for a mesh of {n} vertices")
        if self.target_positions is not None:
            if self.target_positions.shape != (n, 3):
                raise InputError(f"target positions must be ({n}, 3)")
            offset = np.einsum("ij,ij->i", self.target_positions - stylizer.mesh.V, stylizer.normals)
        else:
            offset = np.zeros(n) if self.target_displacement is None else self.target_displacement
            if offset.shape != (n,) or not np.all(np.isfinite(offset)):
                raise InputError(f"target displacement must be {n} finite values")
        r = stylizer.renderer
        self.renderer = DisplacedRenderer(r.V, r.F, r.normals, r.render, r.device)
        self.renderer.build_scene((offset * stylizer.normalizer.scale).astype(np.float32))
        self.colors_t = torch.as_tensor(self.target_colors, device=r.device)
        self.zero = torch.zeros(n, device=r.device)

    @torch.no_grad()
    def target_images(self, hits) -> tuple[torch.Tensor, torch.Tensor, list]:
        """Coloured and gray renders (B, 3, R, R) of the target from the views of ``hits``, and its hits."""
        angles = np.stack([h.angles for h in hits])
        target_hits = self.renderer.cast(angles)
        displacement = torch.as_tensor(self.renderer.scene_displacement, device=self.zero.device)
        colored, gray = self.renderer.images(target_hits, displacement, self.colors_t, gray=True)
        return colored, gray, target_hits

    def loss(self, colored, gray, hits, generator):
        target_colored, target_gray, target_hits = self.target_images(hits)
        both = self._same_face(hits, target_hits) if self.same_face else \
            self._covered(hits) * self._covered(target_hits)
        mse = torch.mean((colored - target_colored) ** 2 * both) + \
            self.geometry_weight * torch.mean((gray - target_gray) ** 2 * both)
        return mse, -float(mse.detach())

    def _covered(self, hits) -> torch.Tensor:
        """(B, 1, R, R) float32: 1 where a view's pixel sees the mesh."""
        size = self.renderer.render.resolution
        mask = torch.zeros(len(hits), size * size, device=self.zero.device)
        for i, h in enumerate(hits):
            mask[i, h.pixels] = 1.0
        return mask.view(len(hits), 1, size, size)

    def _same_face(self, hits, target_hits) -> torch.Tensor:
        """(B, 1, R, R) float32: 1 where a view's pixel sees the same face in the fit and in the target."""
        size = self.renderer.render.resolution
        faces = torch.full((2, len(hits), size * size), -1, dtype=torch.int64, device=self.zero.device)
        for k, views in enumerate((hits, target_hits)):
            for i, h in enumerate(views):
                faces[k, i, h.pixels] = h.fid
        return ((faces[0] == faces[1]) & (faces[0] >= 0)).to(torch.float32).view(len(hits), 1, size, size)

    def score_views(self, images):
        return None
