"""The click-only iterations' Adam: the same steps as torch's, bit for bit, and a torch Adam that carries on from it."""

import torch

from hl.field import FieldMLP
from hl.refine.click_adam import ClickAdam


def loss_of(mlp, step):
    points = torch.linspace(-1, 1, 96).reshape(32, 3) * (1 + step)
    return (mlp.log_odds(points) - torch.sin(points[:, 0] * 3)).pow(2).mean()


def step_each(pairs, step):
    """One step of each (network, optimiser) pair on the same loss."""
    for mlp, optimizer in pairs:
        optimizer.zero_grad()
        loss_of(mlp, step).backward()
        optimizer.step()


def twin_networks():
    torch.manual_seed(0)
    a = FieldMLP(width=32, depth=2)
    b = FieldMLP(width=32, depth=2)
    b.load_state_dict(a.state_dict())
    return a, b


def test_click_adam_steps_as_torch_adam_with_a_changing_learning_rate():
    ours, theirs = twin_networks()
    adam = ClickAdam(ours.parameters())
    reference = torch.optim.Adam(theirs.parameters(), lr=1.0, foreach=True)
    for step in range(6):
        lr = 2e-3 * min(1.0, (step + 1) / 4)  # a warm-up, as the click-only iterations have
        adam.lr = lr
        reference.param_groups[0]["lr"] = lr
        step_each(((ours, adam), (theirs, reference)), step)
    for p, q in zip(ours.parameters(), theirs.parameters()):
        assert torch.equal(p, q)  # the same arithmetic, bit for bit
    assert not torch.equal(ours.net[0].weight, twin_networks()[0].net[0].weight)  # it did move


def test_a_torch_adam_made_from_it_continues_from_its_moments():
    ours, theirs = twin_networks()
    adam = ClickAdam(ours.parameters(), lr=1e-3)
    reference = torch.optim.Adam(theirs.parameters(), lr=1e-3, foreach=True)
    for step in range(3):
        step_each(((ours, adam), (theirs, reference)), step)
    handed = adam.to_torch(lr=5e-4)
    reference.param_groups[0]["lr"] = 5e-4
    assert handed.param_groups[0]["lr"] == 5e-4
    for step in range(3, 5):
        step_each(((ours, handed), (theirs, reference)), step)
    for p, q in zip(ours.parameters(), theirs.parameters()):
        assert torch.equal(p, q)  # the same arithmetic, bit for bit
    assert float(handed.state[next(iter(handed.state))]["step"]) == 5
