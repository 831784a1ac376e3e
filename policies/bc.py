"""Behaviour cloning head: a Gaussian mixture over the next joint targets, trained by NLL.

robomimic's BC-GMM convention (REFERENCES.md): ``modes`` components with diagonal covariances,
the std through softplus plus a floor ``min_std`` (1e-4 there), the mixture weights through a
softmax, the loss the negative log-likelihood of the demonstrated action (it goes negative once the
fit is tight: that is normal). Actions are normalised (``ActionNorm``) before they are scored, and
the statistics travel with the checkpoint. At run time the action is deterministic, the mean of
the most likely mode, or sampled.

This module holds the head, its loss and the action statistics; the policy network on the
representation, BC training and the runtime Policy are the BC stage's (not built yet).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812


@dataclass(frozen=True)
class Mixture:
    """A batch of diagonal Gaussian mixtures: logits (B, M), means (B, M, D), stds (B, M, D)."""

    logits: torch.Tensor
    means: torch.Tensor
    stds: torch.Tensor

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """log p(x) of (B, D) points -> (B,)."""
        z = (x[:, None, :] - self.means) / self.stds
        comp = -0.5 * (z**2).sum(-1) - self.stds.log().sum(-1) - 0.5 * x.shape[-1] * math.log(2.0 * math.pi)
        return torch.logsumexp(F.log_softmax(self.logits, dim=-1) + comp, dim=-1)

    def mode(self) -> torch.Tensor:
        """The mean of the most likely component (the deterministic action), (B, D)."""
        k = self.logits.argmax(-1)
        return self.means[torch.arange(self.means.shape[0]), k]

    def sample(self, generator: torch.Generator | None = None) -> torch.Tensor:
        """One draw per batch element, (B, D)."""
        k = torch.multinomial(F.softmax(self.logits, -1), 1, generator=generator).squeeze(-1)
        idx = torch.arange(self.means.shape[0])
        eps = torch.randn(self.means[idx, k].shape, generator=generator)
        return self.means[idx, k] + self.stds[idx, k] * eps


class GMMHead(nn.Module):
    """features (B, F) -> Mixture over D-dimensional actions with ``modes`` components."""

    def __init__(self, in_dim: int, action_dim: int, modes: int = 5, min_std: float = 1e-4) -> None:
        super().__init__()
        if modes < 1:
            raise ValueError(f"a mixture needs at least 1 mode, got {modes}")
        if not min_std > 0.0:
            raise ValueError(f"min_std must be > 0, got {min_std}")
        self.modes, self.action_dim, self.min_std = modes, action_dim, min_std
        self.out = nn.Linear(in_dim, modes * (1 + 2 * action_dim))

    def forward(self, h: torch.Tensor) -> Mixture:
        m, d = self.modes, self.action_dim
        y = self.out(h)
        logits, mu, s = y[:, :m], y[:, m : m + m * d], y[:, m + m * d :]
        stds = F.softplus(s.reshape(-1, m, d)) + self.min_std
        return Mixture(logits=logits, means=mu.reshape(-1, m, d), stds=stds)


def nll(mix: Mixture, actions: torch.Tensor) -> torch.Tensor:
    """Mean negative log-likelihood of (B, D) actions under the mixtures."""
    return -mix.log_prob(actions).mean()


@dataclass(frozen=True)
class ActionNorm:
    """Per-dimension normalisation of actions: (a - mean) / std; mean, std (D,) [rad]."""

    mean: torch.Tensor
    std: torch.Tensor

    @staticmethod
    def fit(actions: torch.Tensor, min_std: float = 1e-3) -> ActionNorm:
        """From demonstrated actions (N, D); a dimension that barely moves gets ``min_std``."""
        if actions.ndim != 2 or actions.shape[0] < 2:
            raise ValueError(f"fitting action statistics needs (N >= 2, D) actions, got {tuple(actions.shape)}")
        return ActionNorm(actions.mean(0), actions.std(0).clamp_min(min_std))

    def normalize(self, a: torch.Tensor) -> torch.Tensor:
        return (a - self.mean) / self.std

    def denormalize(self, a: torch.Tensor) -> torch.Tensor:
        return a * self.std + self.mean
