"""The four losses on tiny batches, the term switches, and where gradients flow."""

from __future__ import annotations

import pytest
import torch

from policies.config import LossesConfig, ModelConfig
from policies.encoders import build_encoder
from policies.representation import RepresentationModel, compute_losses, temporal_loss, triplet_loss

torch.set_num_threads(1)


def _pair_embeddings(gap: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Two properties on the unit circle: each pair of same-property points at distance ~0.1, the
    two properties separated by ``gap`` radians."""
    ang = torch.tensor([0.0, 0.1, gap, gap + 0.1])
    return torch.stack([ang.cos(), ang.sin()], 1), torch.tensor([0, 0, 1, 1])


@pytest.mark.parametrize("mining", ["batch_hard", "batch_all"])
def test_triplet_zero_when_margin_holds(mining: str) -> None:
    emb, lab = _pair_embeddings(gap=2.0)  # negatives ~1.7 away, positives 0.1: margin 0.2 holds
    assert float(triplet_loss(emb, lab, margin=0.2, mining=mining)) == 0.0


@pytest.mark.parametrize("mining", ["batch_hard", "batch_all"])
def test_triplet_positive_when_margin_violated(mining: str) -> None:
    emb, lab = _pair_embeddings(gap=0.15)  # a negative closer than a positive + margin
    loss = triplet_loss(emb, lab, margin=0.2, mining=mining)
    assert float(loss) > 0.0


def test_triplet_batch_hard_value() -> None:
    # anchor 0 at x=0: positive at 1 (d=1), negative at 1.5 (d=1.5): max(0, 1 - 1.5 + 1) = 0.5
    emb = torch.tensor([[0.0], [1.0], [1.5], [10.0]])
    lab = torch.tensor([0, 0, 1, 1])
    # anchors: 0 -> pos 1.0, neg 1.5 -> 0.5; 1 -> pos 1.0, neg 0.5 -> 1.5; 2 -> pos 8.5, neg 0.5 -> 9.0;
    # 3 -> pos 8.5, neg 9.0 -> 0.5
    assert float(triplet_loss(emb, lab, margin=1.0)) == pytest.approx((0.5 + 1.5 + 9.0 + 0.5) / 4)


def test_triplet_without_negatives_is_zero_with_graph() -> None:
    emb = torch.randn(4, 3, requires_grad=True)
    loss = triplet_loss(emb, torch.zeros(4, dtype=torch.long), margin=0.2)
    assert float(loss.detach()) == 0.0
    loss.backward()  # a graph exists (no error)


def test_triplet_unknown_mining() -> None:
    emb, lab = _pair_embeddings(1.0)
    with pytest.raises(ValueError, match="batch_hard, batch_all"):
        triplet_loss(emb, lab, 0.2, mining="semi")


def test_temporal_loss_low_for_correct_order_high_for_wrong() -> None:
    targets = torch.tensor([[2, 0, 3, 1]])
    right = torch.nn.functional.one_hot(targets, 4).float() * 20.0
    wrong = torch.nn.functional.one_hot(targets.flip(-1), 4).float() * 20.0
    assert float(temporal_loss(right, targets)) < 1e-6
    assert float(temporal_loss(wrong, targets)) > 10.0


def _model(fine_tune: bool) -> RepresentationModel:
    torch.manual_seed(0)
    return RepresentationModel(build_encoder("small_cnn", fine_tune=fine_tune), n_foods=3, cfg=ModelConfig())


def _batch() -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(1)
    x = torch.rand(8, 3, 32, 32, generator=g)
    food = torch.tensor([0, 1, 2, 0, 1, 2, 0, 1])
    prop = torch.tensor([0, 0, 1, 1, 2, 2, 3, 3])
    full = torch.rand(8, generator=g)
    seq = torch.rand(2, 4, 3, 32, 32, generator=g)
    order = torch.stack([torch.randperm(4, generator=g) for _ in range(2)])
    return x, food, prop, full, seq, order


def test_all_terms_computed_and_weighted() -> None:
    model = _model(True)
    cfg = LossesConfig.model_validate({"ce": {"weight": 2.0}, "fullness": {"weight": 0.5}})
    out = compute_losses(model, cfg, *_batch())
    assert set(out.terms) == {"ce", "triplet", "temporal", "fullness"}
    t = out.terms
    expected = 2.0 * t["ce"] + t["triplet"] + t["temporal"] + 0.5 * t["fullness"]
    assert float(out.total.detach()) == pytest.approx(expected, rel=1e-5)


def test_disabled_terms_are_skipped_and_need_no_inputs() -> None:
    model = _model(True)
    cfg = LossesConfig.model_validate({"triplet": {"enabled": False}, "temporal": {"enabled": False}})
    x, food, prop, full, _, _ = _batch()
    out = compute_losses(model, cfg, x, food, prop, full, None, None)
    assert set(out.terms) == {"ce", "fullness"}


def test_temporal_without_sequences_is_an_error() -> None:
    x, food, prop, full, _, _ = _batch()
    with pytest.raises(ValueError, match="temporal"):
        compute_losses(_model(True), LossesConfig(), x, food, prop, full, None, None)


def test_every_term_disabled_is_an_error() -> None:
    off = {"enabled": False}
    cfg = LossesConfig.model_validate({"ce": off, "triplet": off, "temporal": off, "fullness": off})
    with pytest.raises(ValueError, match="every loss term is disabled"):
        compute_losses(_model(True), cfg, *_batch())


@pytest.mark.parametrize("fine_tune", [True, False])
def test_gradients_reach_the_encoder_only_when_fine_tuning(fine_tune: bool) -> None:
    model = _model(fine_tune)
    model.train()
    compute_losses(model, LossesConfig(), *_batch()).total.backward()
    enc_grads = [p.grad for p in model.encoder.parameters()]
    head_grads = [p.grad for n, p in model.named_parameters() if not n.startswith("encoder.")]
    if fine_tune:
        assert all(g is not None and bool(g.abs().sum() > 0) for g in enc_grads)
    else:
        assert all(g is None for g in enc_grads)
    assert all(g is not None for g in head_grads)


def test_representation_layout() -> None:
    model = _model(True).eval()
    x = torch.rand(5, 3, 32, 32)
    xy = torch.rand(5, 2)
    with torch.no_grad():
        z = model.represent(x, xy)
        f = model.features(x)
    cfg = model.cfg
    assert z.shape == (5, model.z_dim) == (5, cfg.z_vp_dim + cfg.z_u_dim + 3)
    torch.testing.assert_close(z[:, : cfg.z_vp_dim].norm(dim=1), torch.ones(5))  # z_vp unit norm
    torch.testing.assert_close(z[:, -2:], xy)  # (x*, y*) appended as given
    torch.testing.assert_close(z[:, -3], model.fullness(f))  # l
    assert bool(((z[:, -3] > 0) & (z[:, -3] < 1)).all())


def test_order_head_is_permutation_equivariant() -> None:
    model = _model(True).eval()
    zu = torch.randn(1, 4, model.cfg.z_u_dim)
    perm = torch.tensor([2, 0, 3, 1])
    with torch.no_grad():
        a = model.order_logits(zu)[0, perm]
        b = model.order_logits(zu[:, perm])[0]
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
