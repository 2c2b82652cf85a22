"""The click term: a guidance that adds penalties on the field at the clicks to another guidance.

Each iteration the field's log-odds z are evaluated directly at vertices
(not through the renderer) for two terms next to the wrapped guidance:

    loss = guidance loss
         + strength * (mean_c b_c BCE(z_c, t_c)                     the clicked vertices
                       + sum_i w_i BCE(z_i, t_i) / sum_i w_i)       what they spread to
         + hold * (mean_r h_r (z_r - z0_r)^2 + mean_j h_j (z_j - z0_j)^2)   held: at risk, and all

The click term pulls each clicked vertex and what it spreads to (see
:mod:`hl.refine.neighbourhood`: label t, weight w) to "in" or "out"; b grows
while a clicked vertex is still on the wrong side (a penalty method: the
network obeys every click it can; what it cannot draw, :mod:`hl.refine.snap`
settles on the surface). The hold term keeps the log-odds where the
source field had them (z0), with the weight h = 1 - w (1 wherever no click
reaches): without it, the quickest way for the optimiser to obey one click
is to shift the whole field. Half of its samples are drawn among the held
vertices *at risk*, those close in space to a constrained one (the field is
smooth in space, so that is where a click drags the field along). Log-odds
rather than p, because the fitted field is saturated (p = 1e-4 or 0.9999)
and p barely moves until the mask has already flipped.

:meth:`ClickConstraint.click_loss` is the two terms alone: a *click-only*
iteration, which needs no rendering and no guidance, so it costs tens of
milliseconds on a CPU where a CLIP iteration costs a second or more.
"""

from __future__ import annotations

import numpy as np
import torch

from ..guidance import Guidance
from .neighbourhood import ClickTargets

#: Each iteration a clicked vertex is still on the wrong side, its weight grows by this factor
#: (up to MAX_BOOST): a penalty method, so that the network obeys every click it can.
BOOST_GROWTH = 1.1
MAX_BOOST = 1e4
#: Held vertices drawn each iteration for the hold term (a random sample keeps big meshes cheap).
HOLD_SAMPLES = 1024
#: Constrained vertices drawn each iteration for the click term (the clicks themselves always).
CLICK_SAMPLES = 512
#: At most this many held vertices at risk, and as many of all, are the hold term's pool (its start
#: values are computed once; on a million-vertex mesh, a random choice of them).
HOLD_POOL = 16384
#: Held vertices this close in space (normalised frame: the mesh fills the unit sphere) to a constrained
#: one are at risk: the field is smooth in space, so moving it at the clicks moves it there too. Half of
#: the hold term's samples are drawn from them, half from all held vertices.
RISK_DISTANCE = 0.15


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
        Held vertices drawn for the hold term each iteration, half of them among those at risk
        (see :data:`RISK_DISTANCE`).
    click_samples : int
        Constrained vertices drawn for the click term each iteration (all of them when fewer;
        the clicked vertices always).
    seed : int
        Seeds the choice of :data:`HOLD_POOL` held vertices on big meshes.
    offsets : (n,) float array, optional
        The source field's surface correction at every vertex (log-odds added to the network's; it
        stays as it is, so it cancels in the hold term).

    Attributes
    ----------
    name : str
        The wrapped guidance's name, so a refined run records the guidance
        it continued with (``clip`` runs refine again with CLIP).
    risky : (r,) int64
        Every held vertex at risk (the hold term draws from at most ``HOLD_POOL`` of them).
    """

    def __init__(self, guidance: Guidance, mlp: torch.nn.Module, V_unit: np.ndarray, targets: ClickTargets,
                 strength: float, hold: float, hold_samples: int = HOLD_SAMPLES, click_samples: int = CLICK_SAMPLES,
                 seed: int = 0, offsets: np.ndarray | None = None):
        device = next(mlp.parameters()).device
        self.guidance, self.mlp, self.device = guidance, mlp, device
        self.strength, self.hold = float(strength), float(hold)
        self.hold_samples, self.click_samples = int(hold_samples), int(click_samples)
        self.name = guidance.name
        V_unit = np.asarray(V_unit, np.float32)
        clicked = targets.clicked
        order = np.argsort(~clicked, kind="stable")  # the clicks first: always in the click term's sample
        self.n_clicked = int(clicked.sum())
        self.points = torch.as_tensor(V_unit[targets.vertices[order]], device=device)
        self.targets = torch.as_tensor(targets.targets[order], device=device)
        self.weights = torch.as_tensor(targets.weights[order], device=device)
        self.offsets = torch.as_tensor(np.zeros(len(order), np.float32) if offsets is None
                                       else np.asarray(offsets, np.float32)[targets.vertices[order]], device=device)
        self.boost = torch.ones(self.n_clicked, device=device)
        # the held vertices the hold term draws from: those at risk, and all (at most HOLD_POOL of each)
        rng = np.random.default_rng(seed)
        free = np.flatnonzero(targets.hold > 0)
        risky = self.risky = free[at_risk(V_unit[free], V_unit[targets.vertices])]
        pools = [_at_most(risky, HOLD_POOL, rng), _at_most(free, HOLD_POOL, rng)]
        self.pool_sizes = [len(pool) for pool in pools]
        held = np.concatenate(pools)
        self.held_points = torch.as_tensor(V_unit[held], device=device)
        self.held_weight = torch.as_tensor(targets.hold[held], device=device)
        with torch.no_grad():  # in chunks, as the field is queried elsewhere: (n, 256) activations on 1M vertices
            self.held_start = torch.cat([logit(mlp, chunk) for chunk in torch.split(self.held_points, 65536)]) \
                if len(held) else torch.zeros(0, device=device)

    def prepare(self, shader, F) -> None:
        self.guidance.prepare(shader, F)

    def _draw(self, generator: torch.Generator | None):
        """Indices into the constrained vertices (the clicks first) and into the held pool for one iteration."""
        k, n = self.n_clicked, len(self.points)
        if n > max(self.click_samples, k) and generator is not None:
            rest = torch.randperm(n - k, generator=generator)[:max(self.click_samples - k, 0)].to(self.device)
            constrained = torch.cat([torch.arange(k, device=self.device), k + rest])
        else:
            constrained = torch.arange(n, device=self.device)
        held, offset = [], 0
        half = max(self.hold_samples // 2, 1)
        for size in self.pool_sizes:
            if self.hold > 0 and size:
                pick = torch.randperm(size, generator=generator)[:half] if size > half and generator is not None \
                    else torch.arange(size)
                held.append(offset + pick.to(self.device))
            offset += size
        return constrained, held

    def terms(self, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(click term, hold term), 0-d tensors, from one evaluation of the field at the drawn vertices.

        Click term: the mean binary cross-entropy of the field's log-odds against the labels at
        the clicked vertices (each boosted while it is on the wrong side), plus the weighted mean
        over what they spread to (with more of those than ``click_samples``, a random draw). Hold term: the weighted mean squared change of the log-odds at
        held vertices at risk, plus the same at held vertices drawn from all.
        """
        constrained, held = self._draw(generator)
        k = self.n_clicked
        z = logit(self.mlp, torch.cat([self.points[constrained]] + [self.held_points[h] for h in held]))
        zc, zh = z[:len(constrained)], torch.split(z[len(constrained):], [len(h) for h in held])
        zc = zc + self.offsets[constrained]
        targets, weights = self.targets[constrained], self.weights[constrained]
        bce = torch.nn.functional.binary_cross_entropy_with_logits(zc, targets, reduction="none")
        with torch.no_grad():  # a clicked vertex on the wrong side weighs more every iteration until obeyed
            side = torch.where(targets[:k] > 0.5, zc[:k], -zc[:k])  # > 0: obeyed
            self.boost = torch.where(side < 0, (self.boost * BOOST_GROWTH).clamp(max=MAX_BOOST), self.boost)
        clicks = (self.boost * bce[:k]).mean() if k else torch.zeros((), device=self.device)
        if len(constrained) > k:  # what the clicks spread to weighs as much as the clicks together
            clicks = clicks + (weights[k:] * bce[k:]).sum() / weights[k:].sum()
        hold = torch.zeros((), device=self.device)
        for h, zi in zip(held, zh):
            hold = hold + (self.held_weight[h] * (zi - self.held_start[h]) ** 2).mean()
        return clicks, hold

    def click_loss(self, generator: torch.Generator) -> tuple[torch.Tensor, float]:
        """The click term and the hold term alone, without the guidance (a click-only iteration).

        Returns (loss to minimise, minus the click term: what the loop logs as similarity).
        """
        clicks, hold = self.terms(generator)
        return self.strength * clicks + self.hold * hold, -float(clicks.detach())

    def loss(self, images, views, generator):
        loss, similarity = self.guidance.loss(images, views, generator)
        clicks, hold = self.terms(generator)
        total = loss + self.strength * clicks + self.hold * hold
        if self.guidance.name == "none":  # nothing else to log: how far the clicks are from obeyed
            similarity = -float(clicks.detach())
        return total, similarity

    def score_views(self, images):
        return self.guidance.score_views(images)


def _at_most(ids: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    return ids if len(ids) <= k else np.sort(rng.choice(ids, k, replace=False))


def at_risk(held: np.ndarray, constrained: np.ndarray, distance: float = RISK_DISTANCE) -> np.ndarray:
    """Indices (k,) int64 into ``held`` (h, 3) of the points within ``distance`` of a ``constrained`` (c, 3) one."""
    from scipy.spatial import cKDTree

    if len(held) == 0 or len(constrained) == 0:
        return np.zeros(0, np.int64)
    gap, _ = cKDTree(constrained).query(held, distance_upper_bound=distance, workers=-1)
    return np.flatnonzero(np.isfinite(gap)).astype(np.int64)


def logit(mlp, points: torch.Tensor) -> torch.Tensor:
    """The field's log-odds at normalised ``points`` (N, 3): (N,) float32 (:meth:`hl.field.FieldMLP.log_odds`)."""
    return mlp.log_odds(points)
