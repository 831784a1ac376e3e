"""The BC head's Gaussian mixture: NLL against hand-computed values, the deterministic action,
the std floor, sampling, and action normalisation."""

from __future__ import annotations

import math

import pytest
import torch

from policies.bc import ActionNorm, GMMHead, Mixture, nll

torch.set_num_threads(1)


def test_single_gaussian_nll_by_hand() -> None:
    # N(x; mu = (1, -1), sigma = (0.5, 4)) at x = (2, 0):
    # log p = -0.5 * ((1 / 0.5)^2 + (1 / 4)^2) - log(0.5 * 4) - log(2 pi) = -2.03125 - log 2 - log(2 pi)
    # (the sigmas' product is not 1, so the log sigma term counts)
    mix = Mixture(logits=torch.zeros(1, 1), means=torch.tensor([[[1.0, -1.0]]]), stds=torch.tensor([[[0.5, 4.0]]]))
    expected = 2.03125 + math.log(2.0) + math.log(2 * math.pi)
    assert float(nll(mix, torch.tensor([[2.0, 0.0]]))) == pytest.approx(expected, rel=1e-6)


def test_two_mode_mixture_nll_by_hand() -> None:
    # weights 0.25 / 0.75 (logits 0, log 3), stds 0.5 and 2, means -1 and +2 in 1-D, at x = 0:
    # p = 0.25 N(0; -1, 0.5) + 0.75 N(0; 2, 2) = (0.25 e^-2 / 0.5 + 0.75 e^-0.5 / 2) / sqrt(2 pi)
    mix = Mixture(
        logits=torch.tensor([[0.0, math.log(3.0)]]),
        means=torch.tensor([[[-1.0], [2.0]]]),
        stds=torch.tensor([[[0.5], [2.0]]]),
    )
    p = (0.25 * math.exp(-2.0) / 0.5 + 0.75 * math.exp(-0.5) / 2.0) / math.sqrt(2 * math.pi)
    assert float(nll(mix, torch.tensor([[0.0]]))) == pytest.approx(-math.log(p), rel=1e-6)
    # the deterministic action is the mean of the most likely mode, not the mixture's mean
    torch.testing.assert_close(mix.mode(), torch.tensor([[2.0]]))


def test_head_shapes_std_floor_and_gradients() -> None:
    torch.manual_seed(0)
    head = GMMHead(in_dim=8, action_dim=6, modes=5, min_std=1e-4)
    with torch.no_grad():
        head.out.bias.fill_(-50.0)  # softplus(-50) ~ 0: the floor decides
    h = torch.randn(3, 8, requires_grad=True)
    mix = head(h)
    assert mix.logits.shape == (3, 5) and mix.means.shape == (3, 5, 6) and mix.stds.shape == (3, 5, 6)
    assert bool((mix.stds >= 1e-4).all())
    loss = nll(head(h), torch.zeros(3, 6))
    loss.backward()
    assert h.grad is not None and bool(h.grad.abs().sum() > 0)


def test_fitting_lowers_the_nll_below_zero() -> None:
    torch.manual_seed(0)
    head = GMMHead(in_dim=1, action_dim=2, modes=2)
    x = torch.ones(64, 1)
    a = torch.tensor([[0.3, -0.2]]).repeat(64, 1) + 0.01 * torch.randn(64, 2)
    opt = torch.optim.Adam(head.parameters(), lr=0.05)
    first = float(nll(head(x), a).detach())
    for _ in range(300):
        opt.zero_grad()
        loss = nll(head(x), a)
        loss.backward()
        opt.step()
    assert float(loss.detach()) < min(first, 0.0)  # a tight fit has a negative NLL
    torch.testing.assert_close(head(x[:1]).mode(), torch.tensor([[0.3, -0.2]]), atol=0.02, rtol=0.0)


def test_sampling_is_seeded_and_follows_the_weights() -> None:
    mix = Mixture(
        logits=torch.tensor([[0.0, math.log(9.0)]]).repeat(2000, 1),
        means=torch.tensor([[[-5.0], [5.0]]]).repeat(2000, 1, 1),
        stds=torch.full((2000, 2, 1), 0.1),
    )
    a = mix.sample(torch.Generator().manual_seed(1))
    b = mix.sample(torch.Generator().manual_seed(1))
    assert torch.equal(a, b)
    assert 0.85 < float((a > 0).float().mean()) < 0.95  # weight 0.9 on the +5 mode


def test_action_norm_round_trip_and_errors() -> None:
    a = torch.tensor([[0.0, 1.0, 2.0], [2.0, 1.0, 4.0], [4.0, 1.0, 6.0]])
    norm = ActionNorm.fit(a)
    assert float(norm.std[1]) == pytest.approx(1e-3)  # a joint that never moves keeps a floor
    torch.testing.assert_close(norm.denormalize(norm.normalize(a)), a)
    torch.testing.assert_close(norm.normalize(a)[:, 0], torch.tensor([-1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="N >= 2"):
        ActionNorm.fit(a[:1])
    with pytest.raises(ValueError, match="at least 1 mode"):
        GMMHead(4, 6, modes=0)
