"""The optimiser of the click-only iterations: Adam, written out.

``torch.optim`` imports ``torch._dynamo`` the first time an optimiser is
made (about 2 s on a 2-core CPU), and a refinement of clicks alone needs
nothing else of it: that import was a fifth of the start-up of
``hl refine``. So the click-only iterations (and guided ones without
rendering) step the network with :class:`ClickAdam`, Kingma and Ba's
update with torch's default constants, the same arithmetic as
``torch.optim.Adam``; guided iterations with rendering go through the
highlighter's step, which takes a torch optimiser (a gradient scaler needs
one), and get a ``torch.optim.Adam`` that carries on from the moments so
far (:meth:`ClickAdam.to_torch`).
"""

from __future__ import annotations

import math

import torch

#: torch.optim.Adam's defaults.
BETAS = (0.9, 0.999)
EPS = 1e-8


class ClickAdam:
    """Adam on some parameters, without weight decay or amsgrad.

    Parameters
    ----------
    params : iterable of torch.Tensor
        What it optimises (``requires_grad``).
    lr : float
        Learning rate; :attr:`lr` may be changed between steps (a warm-up).
    """

    def __init__(self, params, lr: float = 1e-3):
        self.params = [p for p in params if p.requires_grad]
        self.lr = lr
        self.steps = 0
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        """One update of every parameter with a gradient."""
        beta1, beta2 = BETAS
        self.steps += 1
        step_size = self.lr / (1.0 - beta1 ** self.steps)
        root_correction = math.sqrt(1.0 - beta2 ** self.steps)
        for p, m, v in zip(self.params, self.exp_avg, self.exp_avg_sq):
            if p.grad is None:
                continue
            m.lerp_(p.grad, 1.0 - beta1)
            v.mul_(beta2).addcmul_(p.grad, p.grad, value=1.0 - beta2)
            p.addcdiv_(m, (v.sqrt() / root_correction).add_(EPS), value=-step_size)

    def to_torch(self, lr: float) -> torch.optim.Adam:
        """A ``torch.optim.Adam`` at ``lr`` over the same parameters that continues from these moments."""
        optimizer = torch.optim.Adam(self.params, lr=lr, betas=BETAS, eps=EPS, foreach=True)
        if self.steps:
            state = {i: {"step": torch.tensor(float(self.steps)), "exp_avg": m.clone(), "exp_avg_sq": v.clone()}
                     for i, (m, v) in enumerate(zip(self.exp_avg, self.exp_avg_sq))}
            optimizer.load_state_dict({"state": state, "param_groups": [
                {**optimizer.state_dict()["param_groups"][0], "lr": lr}]})
        return optimizer
