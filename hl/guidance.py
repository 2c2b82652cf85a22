"""What the field is optimised against.

A guidance turns the rendered views of one iteration into a loss. The
default :class:`ClipGuidance` is the paper's: augment, encode with CLIP,
average the view embeddings, loss = minus the cosine similarity with the
prompt's embedding. :class:`TargetGuidance` instead renders known
per-vertex target probabilities through the same views and uses an
image-space loss; it proves that field + renderer + views + optimiser can
localise a region from a 2D signal (which is what CLIP supplies), and
needs no weights.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch

from .augment import augment_batch, to_clip_input
from .clip_model import ClipModel
from .config import AugmentConfig
from .shading import Shader, vertex_values_to_pixels
from .views import View


class Guidance(Protocol):
    """Interface of a guidance; ``prepare`` is called once before the loop."""

    name: str

    def prepare(self, shader: Shader, F: torch.Tensor) -> None: ...

    def loss(self, images: torch.Tensor, views: list[View], generator: torch.Generator
             ) -> tuple[torch.Tensor, float]:
        """(loss to minimise, similarity to log) for images (B, 3, R, R)."""
        ...

    def score_views(self, images: torch.Tensor) -> np.ndarray | None:
        """Per-view score (B,) for primary-view selection, or None if the guidance has no preference."""
        ...


class ClipGuidance:
    """The paper's CLIP loss for one prompt.

    The loss's image embeddings are computed in ``clip.precision``; the text
    embedding and the primary-view scores always in fp32.

    Parameters
    ----------
    clip : ClipModel
    prompt : str
    augment : AugmentConfig
    """

    name = "clip"

    def __init__(self, clip: ClipModel, prompt: str, augment: AugmentConfig):
        self.clip, self.prompt, self.augment = clip, prompt, augment
        self.text = clip.encode_text(prompt)

    def prepare(self, shader: Shader, F: torch.Tensor) -> None:
        pass

    def _embed(self, images: torch.Tensor, precision: str | None = None) -> torch.Tensor:
        clip_input = to_clip_input(images, self.clip.image_size, self.clip.mean, self.clip.std)
        return self.clip.encode_images(clip_input, precision)

    def loss(self, images, views, generator):
        augmented = augment_batch(images, self.augment, generator)
        mean = self._embed(augmented).mean(dim=0)
        similarity = torch.dot(mean / mean.norm(), self.text)
        return -similarity, float(similarity.detach())

    @torch.no_grad()
    def score_views(self, images):
        # fp32 whatever the loop's precision: an argmax over a dozen close scores picks the primary view
        return (self._embed(images, "fp32") @ self.text).cpu().numpy()


class TargetGuidance:
    """Fit the field to known per-vertex probabilities through the renderer.

    Parameters
    ----------
    target : (n,) array_like of float in [0, 1]
        Target probability per vertex of the mesh being highlighted.
    """

    name = "target"

    def __init__(self, target):
        self.target_values = torch.as_tensor(np.asarray(target, dtype=np.float32))
        self.shader = None

    def prepare(self, shader: Shader, F: torch.Tensor) -> None:
        self.shader, self.F = shader, F
        self.target_values = self.target_values.to(F.device)

    def loss(self, images, views, generator):
        with torch.no_grad():
            target = self.shader.compose(vertex_values_to_pixels(views, self.target_values, self.F), views)
        mse = torch.mean((images - target) ** 2)
        return mse, -float(mse.detach())

    def score_views(self, images):
        return None
