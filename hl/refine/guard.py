"""The guard of a refinement: never worse than it fixes.

Every few iterations (:data:`hl.refine.refiner.CHECK_EVERY`) the refinement
checks its field against the source's mask, and it ends with the best field
checked, the source's included: a network that flips more beyond the
clicks' reach than it moves where their evidence points is not kept.
:class:`Guard` holds the scores, the best network and what the surface
correction keeps of the network's moves where the source network wins.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import torch

from .constraint import at_risk

#: The guard's checks also watch every vertex whose source log-odds lie this close to the threshold.
WATCH_MARGIN = 2.0


class Guard:
    """Keeps the refinement from making things worse than it fixes: the best field checked.

    A field (the network, with the source's surface correction) is scored by what it does against
    the source's mask (p >= threshold):

    - *collateral*: vertices beyond every click's reach (hold weight 1) that it flips, each 1;
    - *gain*: vertices the clicks reach that it moves to their click's side, each its click weight.

    The lower ``collateral - gain``, the better (ties: the later field). The source field itself is
    a candidate (score 0), so the network never flips more beyond the clicks' reach than it moves
    where they reach. Obeying a click earns no more than its own vertex: next to an opposite click
    (a person clicking along a true edge) that would take a swing of the whole field, and the
    surface correction (:mod:`hl.refine.snap`) obeys it instead.

    The checks during the optimisation evaluate the field only where it can flip: the vertices
    the clicks reach, the held ones close in space to them (``risky``: within
    :data:`~hl.refine.constraint.RISK_DISTANCE`, where a click drags the smooth field along) and
    those within :data:`WATCH_MARGIN` of the threshold anywhere. That is what keeps a check cheap on
    a big mesh. The field kept is then evaluated everywhere once
    (:meth:`verify`, which the correction needs anyway); should flips outside the watched vertices
    make it score worse than the source, the source network is kept instead. Where the source
    network is kept, the network's moves within the clicks' reach go to the surface correction
    (:meth:`reached_moves`): they change nothing beyond the reach.
    """

    def __init__(self, mlp, V_unit: np.ndarray, source_p: np.ndarray, targets, clicks: np.ndarray,
                 labels: np.ndarray, threshold: float, offsets: np.ndarray | None = None,
                 risky: np.ndarray | None = None):
        device = next(mlp.parameters()).device
        V_unit = np.asarray(V_unit, np.float32)
        self.points = torch.as_tensor(V_unit, device=device)
        self.offsets = np.zeros(len(V_unit), np.float32) if offsets is None else np.asarray(offsets, np.float32)
        self.level = math.log(threshold / (1.0 - threshold)) if 0.0 < threshold < 1.0 else 0.0
        source_p = np.asarray(source_p, np.float64)
        self.source = source_p >= threshold
        self.far = np.asarray(targets.hold, np.float32) >= 1.0
        # the vertices a check evaluates (sorted): what the clicks reach, held ones near it, and any near the threshold
        if risky is None:  # the held vertices close in space to the constrained ones (ClickConstraint.risky)
            held = np.flatnonzero(np.asarray(targets.hold) > 0)
            risky = held[at_risk(V_unit[held], V_unit[targets.vertices])]
        near_clicks = risky[self.far[risky]]
        with np.errstate(divide="ignore"):
            z0 = np.log(source_p) - np.log1p(-source_p)
        near_level = np.flatnonzero(np.abs(z0 - self.level) < WATCH_MARGIN)
        self.watched = np.union1d(np.union1d(targets.vertices, near_clicks), near_level).astype(np.int64)
        self.watched_points = self.points[torch.as_tensor(self.watched, device=device)]
        self.watched_offsets = self.offsets[self.watched]
        unwatched = np.ones(len(V_unit), bool)
        unwatched[self.watched] = False
        self.unwatched_far = unwatched & self.far
        # their parts, as positions in ``watched``
        self.w_far = self.far[self.watched]
        self.w_source = self.source[self.watched]
        self.w_clicks = np.searchsorted(self.watched, clicks)
        self.w_reached = np.searchsorted(self.watched, targets.vertices)
        self.labels = labels
        self.reached_weight = targets.weights.astype(np.float64)
        self.reached_label = targets.targets > 0.5
        self.best_score = self.score(self.w_source)
        self.source_state = copy.deepcopy(mlp.state_dict())
        self.best_iteration, self.best_state = 0, self.source_state  # the source field
        self.checks: list[dict] = [{"iteration": 0, **self._parts(self.w_source)}]
        # the moves within the clicks' reach of the best-scoring check that moved any (see reached_moves)
        self.moves_score, self.moves = math.inf, np.zeros(len(self.w_reached), bool)

    def _parts(self, mask: np.ndarray, unseen: int = 0) -> dict:
        """Score of a mask at the watched vertices (``unseen``: flips beyond the reach elsewhere)."""
        collateral = int((mask[self.w_far] != self.w_source[self.w_far]).sum()) + unseen
        wrong = mask[self.w_clicks] != self.labels
        gain = float((self.reached_weight * self._moved(mask)).sum())
        return {"collateral": collateral, "disobeyed": int(wrong.sum()), "gain": round(gain, 3),
                "score": round(collateral - gain, 3)}

    def _moved(self, mask: np.ndarray) -> np.ndarray:
        """(k,) bool over the reached vertices: which a mask at the watched vertices moves to their click's side."""
        reached, before = mask[self.w_reached], self.w_source[self.w_reached]
        return (reached == self.reached_label) & (before != self.reached_label)

    def score(self, mask: np.ndarray) -> float:
        return self._parts(mask)["score"]

    @staticmethod
    def _evaluate(mlp, points, offsets: np.ndarray):
        """The log-odds (k,) float32 at ``points`` with the surface correction ``offsets``, and the class scores."""
        from ..field import class_scores  # looked up per call: tests count the evaluations

        scores = class_scores(mlp, points)
        return (scores[:, 1] - scores[:, 0]).numpy() + offsets, scores

    def check(self, mlp, iteration: int) -> None:
        if self.checks and self.checks[-1]["iteration"] == iteration:
            return
        z, _ = self._evaluate(mlp, self.watched_points, self.watched_offsets)
        mask = z >= self.level
        parts = self._parts(mask)
        self.checks.append({"iteration": iteration, **parts})
        if parts["gain"] > 0 and parts["score"] <= self.moves_score:
            self.moves_score, self.moves = parts["score"], self._moved(mask)
        if parts["score"] <= self.best_score:
            self.best_score, self.best_iteration = parts["score"], iteration
            self.best_state = copy.deepcopy(mlp.state_dict())

    def stalled(self, iteration: int, patience: int) -> bool:
        """Whether the best field checked is at least ``patience`` iterations older than ``iteration``."""
        return iteration - self.best_iteration >= patience

    def behind(self) -> bool:
        """Whether the latest field checked scores worse than the best one."""
        return self.checks[-1]["score"] > self.best_score

    def restore(self, mlp) -> None:
        """Load the best field checked into ``mlp`` (unless it is the last one, which ``mlp`` holds)."""
        if self.checks[-1]["iteration"] != self.best_iteration:
            mlp.load_state_dict(self.best_state)

    def verify(self, mlp) -> tuple[np.ndarray, object]:
        """The field kept (``mlp``, after :meth:`restore`) at every vertex.

        Scored once more with every vertex (the check named ``"whole field"``); should flips beyond
        the watched vertices make it worse than the source, ``mlp`` is set back to the source.

        Returns
        -------
        z : (n,) float32
            Its log-odds, the source's surface correction included.
        scores : (n, 2) float32 tensor
            The network's class scores (:func:`hl.field.class_scores`), from which the result's
            probabilities are read without a second evaluation.
        """
        z, scores = self._evaluate(mlp, self.points, self.offsets)
        if self.best_iteration == 0:
            return z, scores
        mask = z >= self.level
        unseen = int((mask[self.unwatched_far] != self.source[self.unwatched_far]).sum())
        parts = self._parts(mask[self.watched], unseen)
        self.checks.append({"iteration": self.best_iteration, "whole field": True, **parts})
        if parts["score"] > 0:
            mlp.load_state_dict(self.source_state)
            self.best_iteration, self.best_score = 0, 0.0
            z, scores = self._evaluate(mlp, self.points, self.offsets)
        return z, scores

    def reached_moves(self) -> np.ndarray:
        """(k,) bool over the vertices the clicks reach (``targets.vertices``): what to keep on the surface.

        Where the network kept is the source's (after :meth:`verify`), its moves within the reach
        are not lost: those of the best-scoring check among those that moved any (the guard's own
        score, collateral - gain; ties: the later), the moves the network made towards the clicks'
        evidence while flipping least beyond it for what it moved. Kept as surface offsets, they change
        nothing beyond the reach. Where another network is kept: none.
        """
        if self.best_iteration != 0:
            return np.zeros(len(self.w_reached), bool)
        return self.moves

    def record(self) -> dict:
        """What ``run.json`` records: the iteration kept, every check, how many vertices the checks watched
        and how many moves within the reach the correction keeps (:meth:`reached_moves`)."""
        return {"kept_iteration": self.best_iteration, "watched_vertices": int(len(self.watched)),
                "moves_kept_on_the_surface": int(self.reached_moves().sum()), "checks": self.checks}
