"""IMRL's representation: heads on an image encoder, the four losses, and z = [z_vp, z_u, l, x*, y*].

This project's reading of the paper (its code and equations were not published):

- **Visual semantics**: ``z_vp`` = an L2-normalised projection of the encoder features; a linear
  food-type head on the projection before normalisation is trained with cross-entropy (L_CE). (On
  the unit-norm vector itself the logits are bounded by the head's weight norm and L_CE learned
  several times slower.)
- **Physical properties**: the same ``z_vp`` is trained with a triplet loss (L_tri) with the L2
  distance and margin alpha: anchor and positive share a physical property, the negative does not.
  Mining (``batch_hard``, the default, Hermans et al. 2017): batches are P properties x K images;
  for every anchor the farthest same-property image is its positive and the nearest
  other-property image its negative, ``L = mean_a max(0, d(a, p) - d(a, n) + alpha)``.
  ``batch_all`` averages ``max(0, d(a, p) - d(a, n) + alpha)`` over every valid triplet of the
  batch that violates the margin (0 when none does).
- **Temporal dynamics**: ``z_u`` = a projection of the encoder features of one frame. N frames of
  one demonstration are shuffled; a permutation-equivariant self-attention layer over their
  ``z_u`` (no positional encoding) gives each frame N logits, and cross-entropy against the
  frame's original position is L_temp.
- **Geometry**: ``l`` = bowl fullness regressed from the encoder features (sigmoid, MSE loss
  L_full); ``(x*, y*)`` = the interior-point scoop point on the target-food mask
  (``policies.geometry.scoop_point``), computed, not learned.

Total: ``lambda_CE L_CE + lambda_tri L_tri + lambda_temp L_temp + lambda_full L_full``; a disabled
term is not computed at all (the ablations need it).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812

from policies.config import LossesConfig, ModelConfig
from policies.encoders import Encoder


class RepresentationModel(nn.Module):
    """Encoder + heads. Images are (B, 3, H, W) float in [0, 1] (the encoder normalises)."""

    def __init__(self, encoder: Encoder, n_foods: int, cfg: ModelConfig) -> None:
        super().__init__()
        self.encoder = encoder
        self.cfg = cfg
        d = encoder.out_dim
        self.vp_proj = nn.Sequential(nn.Linear(d, 256), nn.ReLU(), nn.Linear(256, cfg.z_vp_dim))
        self.food_head = nn.Linear(cfg.z_vp_dim, n_foods)
        self.u_proj = nn.Sequential(nn.Linear(d, 128), nn.ReLU(), nn.Linear(128, cfg.z_u_dim))
        self.order_attn = nn.TransformerEncoderLayer(
            d_model=cfg.z_u_dim, nhead=4 if cfg.z_u_dim % 4 == 0 else 1, dim_feedforward=2 * cfg.z_u_dim,
            dropout=0.0, batch_first=True,
        )
        self.order_head = nn.Linear(cfg.z_u_dim, cfg.temporal_frames)
        self.fullness_head = nn.Sequential(nn.Linear(d, 64), nn.ReLU(), nn.Linear(64, 1))

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> encoder features (B, D)."""
        out: torch.Tensor = self.encoder(x)
        return out

    def z_vp(self, f: torch.Tensor) -> torch.Tensor:
        """Visual-physical embedding (B, z_vp_dim), unit L2 norm."""
        return F.normalize(self.vp_proj(f), dim=-1)

    def food_logits(self, f: torch.Tensor) -> torch.Tensor:
        """Food-type logits (B, n_foods), from the visual-physical projection before normalisation."""
        out: torch.Tensor = self.food_head(self.vp_proj(f))
        return out

    def z_u(self, f: torch.Tensor) -> torch.Tensor:
        """Temporal-dynamics embedding (B, z_u_dim)."""
        out: torch.Tensor = self.u_proj(f)
        return out

    def fullness(self, f: torch.Tensor) -> torch.Tensor:
        """Bowl fullness l (B,) in (0, 1)."""
        return torch.sigmoid(self.fullness_head(f)).squeeze(-1)

    def order_logits(self, z_u_seq: torch.Tensor) -> torch.Tensor:
        """(B, N, z_u_dim) shuffled frames -> (B, N, N) logits of each frame's original position."""
        out: torch.Tensor = self.order_head(self.order_attn(z_u_seq))
        return out

    def represent(self, x: torch.Tensor, scoop_xy: torch.Tensor) -> torch.Tensor:
        """z = [z_vp, z_u, l, x*, y*] of images (B, 3, H, W) with their scoop points (B, 2) ->
        (B, z_vp_dim + z_u_dim + 3)."""
        f = self.features(x)
        return torch.cat([frame_z(self.vp_proj, self.u_proj, self.fullness_head, f), scoop_xy.to(f.dtype)], dim=-1)

    @property
    def z_dim(self) -> int:
        return self.cfg.z_vp_dim + self.cfg.z_u_dim + 3


def frame_z(vp_proj: nn.Module, u_proj: nn.Module, fullness_head: nn.Module, f: torch.Tensor) -> torch.Tensor:
    """One frame's z without the scoop point, [z_vp (unit norm), z_u, l], from encoder features
    f (..., D) and the three heads: what ``RepresentationModel.z_vp``, ``z_u`` and ``fullness`` give."""
    return torch.cat([F.normalize(vp_proj(f), dim=-1), u_proj(f), torch.sigmoid(fullness_head(f))], dim=-1)


def triplet_loss(emb: torch.Tensor, labels: torch.Tensor, margin: float, mining: str = "batch_hard") -> torch.Tensor:
    """Triplet loss with the L2 distance. emb (B, D), labels (B,) int; see the module docstring.
    Returns 0 (with a graph) when no anchor has both a positive and a negative in the batch."""
    d = torch.cdist(emb, emb, p=2.0)
    same = labels[:, None] == labels[None, :]
    eye = torch.eye(len(labels), dtype=torch.bool, device=emb.device)
    pos_mask, neg_mask = same & ~eye, ~same
    valid = pos_mask.any(1) & neg_mask.any(1)
    if not bool(valid.any()):
        return emb.sum() * 0.0
    if mining == "batch_hard":
        hardest_pos = torch.where(pos_mask, d, torch.full_like(d, -1.0)).max(1).values
        hardest_neg = torch.where(neg_mask, d, torch.full_like(d, float("inf"))).min(1).values
        return F.relu(hardest_pos - hardest_neg + margin)[valid].mean()
    if mining == "batch_all":
        t = d[:, :, None] - d[:, None, :] + margin  # (anchor, positive, negative)
        ok = pos_mask[:, :, None] & neg_mask[:, None, :]
        losses = F.relu(t)[ok]
        active = losses > 0
        return losses[active].mean() if bool(active.any()) else emb.sum() * 0.0
    raise ValueError(f"unknown triplet mining {mining!r}; valid: batch_hard, batch_all")


def temporal_loss(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of each shuffled frame's original position: logits (B, N, N), targets (B, N)."""
    return F.cross_entropy(logits.reshape(-1, logits.shape[-1]), targets.reshape(-1))


@dataclass
class LossTerms:
    """The weighted total and each enabled term (unweighted), as floats for logging."""

    total: torch.Tensor
    terms: dict[str, float]


def compute_losses(
    model: RepresentationModel,
    cfg: LossesConfig,
    images: torch.Tensor | None,
    food: torch.Tensor | None,
    prop: torch.Tensor | None,
    fullness: torch.Tensor | None,
    sequences: torch.Tensor | None,
    order: torch.Tensor | None,
) -> LossTerms:
    """images (B, 3, H, W) with food (B,), prop (B,), fullness (B,) labels; sequences (Bs, N, 3, H, W)
    with order (Bs, N). A disabled term is skipped (its inputs may be None)."""
    terms: dict[str, torch.Tensor] = {}
    need_images = cfg.ce.enabled or cfg.triplet.enabled or cfg.fullness.enabled
    if need_images:
        if images is None:
            raise ValueError("the CE, triplet and fullness terms need a batch of labelled food images")
        f = model.features(images)
        if cfg.ce.enabled and food is not None:
            terms["ce"] = F.cross_entropy(model.food_logits(f), food)
        if cfg.triplet.enabled and prop is not None:
            terms["triplet"] = triplet_loss(model.z_vp(f), prop, cfg.triplet.margin, cfg.triplet.mining)
        if cfg.fullness.enabled and fullness is not None:
            terms["fullness"] = F.mse_loss(model.fullness(f), fullness)
    if cfg.temporal.enabled:
        if sequences is None or order is None:
            raise ValueError("the temporal term needs demonstration sequences; disable losses.temporal or give demos")
        b, n = sequences.shape[:2]
        zu = model.z_u(model.features(sequences.flatten(0, 1))).reshape(b, n, -1)
        terms["temporal"] = temporal_loss(model.order_logits(zu), order)
    weights = {"ce": cfg.ce.weight, "triplet": cfg.triplet.weight, "temporal": cfg.temporal.weight,
               "fullness": cfg.fullness.weight}
    if not terms:
        raise ValueError("every loss term is disabled: enable at least one of losses.ce/triplet/temporal/fullness")
    total = sum((weights[k] * v for k, v in terms.items()), torch.zeros(()))
    return LossTerms(total=total, terms={k: float(v.detach()) for k, v in terms.items()})
