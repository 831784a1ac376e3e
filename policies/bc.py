"""Behaviour cloning head: a Gaussian mixture over the next joint targets, trained by NLL.

robomimic's BC-GMM convention (REFERENCES.md): ``modes`` components with diagonal covariances,
the std through softplus plus a floor ``min_std`` (1e-4 there), the mixture weights through a
softmax, the loss the negative log-likelihood of the demonstrated action (it goes negative once the
fit is tight: that is normal). Actions are normalised (``ActionNorm``) before they are scored, and
the statistics travel with the checkpoint. At run time the action is deterministic, the mean of
the most likely mode, or sampled.

``BCNet`` is the policy network on IMRL's representation. Per step it sees the encoder features of
the last k eye-in-hand frames and of the environment frame, the scoop point (x*, y*) and the last k
joint positions (and, optionally, the time since the scoop's first step; an anchored network can
leave out the joint positions and the scoop point, ``absolute_inputs: false``; a joint-target one
the scoop point, ``scoop_point_input: false``, the SCONE-like baseline's RGB-only input). Each frame's
z = [z_vp, z_u, l] comes from the representation model's heads, which are fine-tuned by the BC loss;
the image trunk stays at its representation-stage weights (``policies.bc_train`` caches its
features). Two outputs: the mixture over the next joint target (as a delta from the current joint
positions by default), and the scoop's progress in [0, 1], which says when the scoop is done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812

from policies.config import BCModelConfig
from policies.encoders import Encoder
from policies.representation import RepresentationModel, frame_z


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


#: the action kind whose targets are tip poses relative to the scoop point (the others: joint targets)
ANCHORED = "anchored"
#: a tip pose: x, y, z [m] (base frame), pitch, yaw [rad] (``imrl_ctrl.sim.planning.tip_params``)
TIP_DIM = 5


def _turn(xy: Any, yaw: Any) -> Any:
    """(..., 2) horizontal offsets turned by yaw (...,) [rad]; numpy or torch."""
    lib = torch if isinstance(xy, torch.Tensor) else np
    c, s = lib.cos(yaw), lib.sin(yaw)
    return lib.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], -1)


def _wrap(a: Any) -> Any:
    """Angles into [-pi, pi) [rad]; numpy or torch."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def action_from_target(target: Any, ref: Any, kind: str) -> Any:
    """What the mixture models for a next target: the target itself (``absolute``), its offset from
    the joint positions ``ref`` (``delta``), or, for a tip-pose target (5,), its pose in the scoop
    anchor's frame ``ref`` (x, y, z, 0, heading) (``anchored``): the offset from the anchor, turned
    so that x lies along the heading, and the yaw relative to the heading (a heading of 0 leaves
    the offset in the base frame's axes). (D,) or (B, D), broadcasting; numpy or torch."""
    if kind == "absolute":
        return target
    d = target - ref
    if kind != ANCHORED:
        return d
    lib = torch if isinstance(d, torch.Tensor) else np
    yaw = ref[..., 4] + 0.0 * d[..., 4]  # broadcast to d's shape
    return lib.concatenate([_turn(d[..., :2], -yaw), d[..., 2:4], _wrap(d[..., 4:5])], -1)


def target_from_action(action: Any, ref: Any, kind: str) -> Any:
    """The inverse of ``action_from_target``: the next target (joints [rad], or a tip pose)."""
    if kind == "absolute":
        return action
    if kind != ANCHORED:
        return action + ref
    lib = torch if isinstance(action, torch.Tensor) else np
    yaw = ref[..., 4] + 0.0 * action[..., 4]
    out = lib.concatenate([_turn(action[..., :2], yaw), action[..., 2:4], action[..., 4:5]], -1) + ref
    return lib.concatenate([out[..., :4], _wrap(out[..., 4:5])], -1)


def action_size(kind: str) -> int:
    """Dimensions of an action: a tip pose (anchored) or a joint target."""
    return TIP_DIM if kind == ANCHORED else 6


def extra_size(kind: str, frames: int, lowest: bool = False, reference: bool = False) -> int:
    """Inputs beyond z, the scoop point, joints and time: for ``anchored`` the last k tip poses
    relative to the anchor, the anchor's level (``bc.model.anchor_z``), with ``lowest`` the
    lowest tip height so far this scoop relative to the anchor, and with ``reference`` the reference
    scoop's pose at this step (``bc.model.reference_scoop``)."""
    if kind != ANCHORED:
        return 0
    return frames * TIP_DIM + 1 + (1 if lowest else 0) + (TIP_DIM if reference else 0)


def frame_z_dim(z_vp_dim: int, z_u_dim: int) -> int:
    """Size of one frame's z without the scoop point: z_vp, z_u and the fullness l."""
    return z_vp_dim + z_u_dim + 1


@dataclass(frozen=True)
class BCOutput:
    """The network's outputs: the mixture over normalised actions and the progress logit (B,)."""

    mixture: Mixture
    progress_logit: torch.Tensor


class BCNet(nn.Module):
    """z-heads + MLP + GMM head. The z heads are the representation model's (``vp_proj``, ``u_proj``,
    ``fullness_head``), passed in and owned here so that BC fine-tunes them.

    Normalisation statistics are buffers (they are saved with the weights): ``q_mean``, ``q_std`` (6,)
    [rad] of the joint inputs, ``act_mean``, ``act_std`` (D,) of the actions, ``x_mean``, ``x_std``
    (E,) of the extra inputs (only when E > 0), ``t_scale`` [s].
    """

    q_mean: torch.Tensor
    q_std: torch.Tensor
    act_mean: torch.Tensor
    act_std: torch.Tensor
    x_mean: torch.Tensor
    x_std: torch.Tensor
    t_scale: torch.Tensor

    def __init__(
        self,
        heads: nn.ModuleDict,
        feat_dim: int,
        z_vp_dim: int,
        z_u_dim: int,
        frames: int,
        hidden: tuple[int, ...],
        modes: int,
        min_std: float,
        time_input: bool,
        action_dim: int = 6,
        z_dropout: float = 0.0,
        extra_dim: int = 0,
        absolute_inputs: bool = True,
        scoop_point_input: bool = True,
    ) -> None:
        super().__init__()
        for key in ("vp_proj", "u_proj", "fullness_head"):
            if key not in heads:
                raise ValueError(f"BCNet needs the representation head {key!r}")
        self.heads = heads
        self.frames, self.time_input, self.action_dim, self.feat_dim = frames, time_input, action_dim, feat_dim
        self.z_dropout, self.extra_dim, self.absolute_inputs = z_dropout, extra_dim, absolute_inputs
        self.scoop_point_input = scoop_point_input and absolute_inputs
        if not absolute_inputs and not extra_dim:
            raise ValueError("a network without absolute inputs needs the anchored extra inputs (extra_dim > 0)")
        zf = frame_z_dim(z_vp_dim, z_u_dim)
        absolute = (2 if self.scoop_point_input else 0) + frames * 6 if absolute_inputs else 0
        in_dim = frames * zf + zf + absolute + (1 if time_input else 0) + extra_dim
        layers: list[nn.Module] = []
        d = in_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        self.mlp = nn.Sequential(*layers)
        self.gmm = GMMHead(d, action_dim, modes, min_std)
        self.progress = nn.Linear(d, 1)
        self.register_buffer("q_mean", torch.zeros(6))
        self.register_buffer("q_std", torch.ones(6))
        self.register_buffer("act_mean", torch.zeros(action_dim))
        self.register_buffer("act_std", torch.ones(action_dim))
        if extra_dim:  # only then: a joint-target checkpoint holds no such buffers
            self.register_buffer("x_mean", torch.zeros(extra_dim))
            self.register_buffer("x_std", torch.ones(extra_dim))
        self.register_buffer("t_scale", torch.ones(()))

    @property
    def action_norm(self) -> ActionNorm:
        """The action statistics held in the buffers."""
        return ActionNorm(self.act_mean, self.act_std)

    def frame_z(self, f: torch.Tensor) -> torch.Tensor:
        """Encoder features (..., F) -> per-frame z = [z_vp (unit norm), z_u, l] (..., zf)."""
        h = self.heads
        return frame_z(h["vp_proj"], h["u_proj"], h["fullness_head"], f)

    def forward(
        self,
        wrist_f: torch.Tensor,
        env_f: torch.Tensor,
        scoop_xy: torch.Tensor,
        q_hist: torch.Tensor,
        t_s: torch.Tensor,
        extra: torch.Tensor | None = None,
    ) -> BCOutput:
        """wrist_f (B, k, F) oldest first, env_f (B, F), scoop_xy (B, 2) normalised image coordinates,
        q_hist (B, k, 6) [rad] oldest first, t_s (B,) [s] since the scoop's first step; extra (B, E)
        the extra inputs (``extra_dim``), unnormalised. Without ``absolute_inputs`` scoop_xy and q_hist
        are not read; without ``scoop_point_input`` scoop_xy is not."""
        b = wrist_f.shape[0]
        qn = (q_hist - self.q_mean) / self.q_std
        zw, ze = self.frame_z(wrist_f).reshape(b, -1), self.frame_z(env_f)
        if self.z_dropout > 0.0:  # only in training mode: F.dropout is the identity in eval
            zw, ze = F.dropout(zw, self.z_dropout, self.training), F.dropout(ze, self.z_dropout, self.training)
        parts = [zw, ze]
        if self.scoop_point_input:
            parts.append(scoop_xy)
        if self.absolute_inputs:
            parts.append(qn.reshape(b, -1))
        if self.time_input:
            parts.append((t_s / self.t_scale)[:, None])
        if self.extra_dim:
            if extra is None or extra.shape != (b, self.extra_dim):
                got = None if extra is None else tuple(extra.shape)
                raise ValueError(f"this network takes extra inputs of shape ({b}, {self.extra_dim}), got {got}")
            parts.append((extra - self.x_mean) / self.x_std)
        h = self.mlp(torch.cat(parts, dim=-1))
        return BCOutput(self.gmm(h), self.progress(h).squeeze(-1))


class PolicyModel(nn.Module):
    """What a deployable checkpoint holds: the image encoder and the BC network (with its z heads).
    The representation stage's training-only heads (food type, frame order) are not part of it."""

    def __init__(self, encoder: Encoder, bc: BCNet, input_size_px: int) -> None:
        super().__init__()
        self.encoder, self.bc, self.input_size_px = encoder, bc, input_size_px


def policy_model_from(rep: RepresentationModel, model_cfg: BCModelConfig, input_size_px: int) -> PolicyModel:
    """A policy on ``rep``'s encoder and z heads (shared with ``rep``, not copied)."""
    heads = nn.ModuleDict({"vp_proj": rep.vp_proj, "u_proj": rep.u_proj, "fullness_head": rep.fullness_head})
    net = BCNet(
        heads,
        rep.encoder.out_dim,
        rep.cfg.z_vp_dim,
        rep.cfg.z_u_dim,
        model_cfg.frames,
        model_cfg.hidden,
        model_cfg.modes,
        model_cfg.min_std,
        model_cfg.time_input,
        action_dim=action_size(model_cfg.action),
        z_dropout=model_cfg.z_dropout,
        extra_dim=extra_size(model_cfg.action, model_cfg.frames, model_cfg.lowest_input, model_cfg.reference_scoop),
        absolute_inputs=model_cfg.absolute_inputs,
        scoop_point_input=model_cfg.scoop_point_input,
    )
    return PolicyModel(rep.encoder, net, input_size_px)
