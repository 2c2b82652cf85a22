"""The click term: a guidance that adds penalties on the field at the clicks to another guidance.

Each iteration the field's log-odds z are evaluated directly at vertices
(not through the renderer) for two terms next to the wrapped guidance:

    loss = guidance loss
         + strength * sum_i b_i w_i BCE(z_i, t_i) / sum_i w_i     (clicks and their disks)
         + hold * mean_j h_j (z_j - z0_j)^2                       (everywhere else)

The click term pulls each clicked vertex and its disk (see
:mod:`hl.refine.neighbourhood`: label t, weight w) to "in" or "out"; b grows
while a clicked vertex is still on the wrong side (a penalty method, so every
click is obeyed in the end). The hold term keeps the log-odds where the
source field had them (z0), with the weight h rising from 0 at the disks to
1 at twice their radius: without it, the quickest way for the optimiser to
obey one click is to shift the whole field. Log-odds rather than p, because
the fitted field is saturated (p = 1e-4 or 0.9999) and p barely moves until
the mask has already flipped.
"""

from __future__ import annotations

import numpy as np
import torch

from ..guidance import Guidance
from .neighbourhood import ClickTargets

#: Each iteration a clicked vertex is still on the wrong side, its weight grows by this factor
#: (up to MAX_BOOST): a penalty method, so that every click is obeyed in the end.
BOOST_GROWTH = 1.05
MAX_BOOST = 1e4
#: Held vertices drawn each iteration for the hold term (a random sample keeps big meshes cheap).
HOLD_SAMPLES = 4096


class NoGuidance:
    """No guidance at all: with :class:`ClickConstraint`, the clicks alone move the field."""

    name = "none"

    def prepare(self, shader, F) -> None:
        pass

    def loss(self, images, views, generator):
        return torch.zeros((), device=images.device), 0.0

    def score_views(self, images):
        return None


class ClickConstraint:
    """``guidance`` plus the click term and the hold term on ``mlp`` (the network being optimised).

    Parameters
    ----------
    guidance : Guidance
        Already prepared (``prepare`` is not called again).
    mlp : FieldMLP
        The network the loop optimises.
    V_unit : (n, 3) float array
        All vertices, normalised (the field's frame).
    targets : ClickTargets
        The constrained vertices, their labels and weights, and the hold weight of every vertex.
    strength : float
        Weight of the click term against the guidance's loss.
    hold : float
        Weight of the hold term (0 = none). ``mlp`` as given is the field it holds to.
    hold_samples : int
        Held vertices drawn for the hold term each iteration (all of them when fewer).

    Attributes
    ----------
    name : str
        The wrapped guidance's name, so a refined run records the guidance
        it continued with (``clip`` runs refine again with CLIP).
    """

    def __init__(self, guidance: Guidance, mlp: torch.nn.Module, V_unit: np.ndarray, targets: ClickTargets,
                 strength: float, hold: float, hold_samples: int = HOLD_SAMPLES):
        device = next(mlp.parameters()).device
        self.guidance, self.mlp = guidance, mlp
        self.strength, self.hold, self.hold_samples = float(strength), float(hold), int(hold_samples)
        self.name = guidance.name
        points = torch.as_tensor(np.asarray(V_unit, np.float32), device=device)
        self.points = points[torch.as_tensor(targets.vertices, device=device)]
        self.targets = torch.as_tensor(targets.targets, device=device)
        self.weights = torch.as_tensor(targets.weights, device=device)
        self.clicked = self.weights == 1  # the clicked vertices themselves (their disks weigh less)
        self.boost = torch.ones_like(self.weights)
        free = np.flatnonzero(targets.hold > 0)
        self.free_points = points[torch.as_tensor(free, device=device)]
        self.free_hold = torch.as_tensor(targets.hold[free], device=device)
        with torch.no_grad():  # in chunks, as the field is queried elsewhere: (n, 256) activations on 1M vertices
            self.free_start = torch.cat([logit(mlp, chunk) for chunk in torch.split(self.free_points, 65536)])

    def prepare(self, shader, F) -> None:
        self.guidance.prepare(shader, F)

    def click_term(self) -> torch.Tensor:
        """Weighted mean binary cross-entropy of the field against the clicks (a 0-d tensor)."""
        z = logit(self.mlp, self.points)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(z, self.targets, reduction="none")
        with torch.no_grad():  # a clicked vertex on the wrong side weighs more every iteration until obeyed
            side = torch.where(self.targets > 0.5, z, -z)  # > 0: obeyed
            wrong = self.clicked & (side < 0)
            self.boost = torch.where(wrong, (self.boost * BOOST_GROWTH).clamp(max=MAX_BOOST), self.boost)
        return (self.boost * self.weights * bce).sum() / self.weights.sum()

    def hold_term(self, generator: torch.Generator) -> torch.Tensor:
        """Weighted mean squared change of the log-odds on held vertices (a 0-d tensor)."""
        n = len(self.free_points)
        if self.hold == 0 or n == 0:
            return torch.zeros((), device=self.points.device)
        if n > self.hold_samples:
            pick = torch.randperm(n, generator=generator)[:self.hold_samples].to(self.points.device)
            points, start, hold = self.free_points[pick], self.free_start[pick], self.free_hold[pick]
        else:
            points, start, hold = self.free_points, self.free_start, self.free_hold
        return (hold * (logit(self.mlp, points) - start) ** 2).mean()

    def loss(self, images, views, generator):
        loss, similarity = self.guidance.loss(images, views, generator)
        clicks = self.click_term()
        total = loss + self.strength * clicks + self.hold * self.hold_term(generator)
        if self.guidance.name == "none":  # nothing else to log: how far the clicks are from obeyed
            similarity = -float(clicks.detach())
        return total, similarity

    def score_views(self, images):
        return self.guidance.score_views(images)


def logit(mlp, points: torch.Tensor) -> torch.Tensor:
    """The field's log-odds ``log(p / (1 - p))`` at normalised ``points`` (N, 3): (N,) float32.

    Read from the network's two class scores rather than from p, so that it
    stays exact where p is saturated (p = 1 - 1e-9 is still a finite logit).
    """
    scores = mlp.net(points)
    return scores[:, 1] - scores[:, 0]
