"""Checkpoints: safetensors + JSON, save then load gives identical outputs, no pickle anywhere."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from policies.checkpoint import (
    CheckpointError,
    load_model_state,
    load_optimizer_state,
    read_checkpoint,
    save_checkpoint,
)
from policies.config import LossesConfig, ModelConfig
from policies.encoders import build_encoder
from policies.representation import RepresentationModel, compute_losses

torch.set_num_threads(1)


def _model(seed: int) -> RepresentationModel:
    torch.manual_seed(seed)
    return RepresentationModel(build_encoder("small_cnn"), n_foods=4, cfg=ModelConfig())


def _step(model: RepresentationModel, opt: torch.optim.Optimizer, seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(8, 3, 32, 32, generator=g)
    labels = torch.tensor([0, 0, 1, 1, 2, 2, 3, 3])
    cfg = LossesConfig.model_validate({"temporal": {"enabled": False}})
    loss = compute_losses(model, cfg, x, labels, labels, torch.rand(8, generator=g), None, None).total
    opt.zero_grad()
    loss.backward()
    opt.step()


def test_save_load_identical_outputs(tmp_path: Path) -> None:
    a = _model(0)
    save_checkpoint(tmp_path / "ck", a, {"k": 1}, {"epoch": 0})
    b = _model(1)  # different initial weights
    x = torch.rand(3, 3, 32, 32)
    with torch.no_grad():
        assert not torch.equal(a.eval().represent(x, torch.zeros(3, 2)), b.eval().represent(x, torch.zeros(3, 2)))
    load_model_state(tmp_path / "ck", b)
    with torch.no_grad():
        assert torch.equal(a.eval().represent(x, torch.zeros(3, 2)), b.eval().represent(x, torch.zeros(3, 2)))
    doc = read_checkpoint(tmp_path / "ck")
    assert doc["config"] == {"k": 1} and doc["meta"] == {"epoch": 0}
    files = sorted(p.name for p in (tmp_path / "ck").iterdir())
    assert files == ["checkpoint.json", "model.safetensors"]  # no pickle file


def test_optimizer_round_trip_continues_identically(tmp_path: Path) -> None:
    a = _model(0)
    opt_a = torch.optim.AdamW(a.parameters(), lr=1e-3)
    _step(a, opt_a, 0)
    save_checkpoint(tmp_path / "ck", a, {}, {}, opt_a)
    b = _model(5)
    opt_b = torch.optim.AdamW(b.parameters(), lr=1e-3)
    doc = read_checkpoint(tmp_path / "ck")
    load_model_state(tmp_path / "ck", b)
    load_optimizer_state(tmp_path / "ck", opt_b, doc)
    _step(a, opt_a, 1)
    _step(b, opt_b, 1)
    for (na, pa), (_, pb) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert torch.equal(pa, pb), na


def test_wrong_model_is_refused(tmp_path: Path) -> None:
    save_checkpoint(tmp_path / "ck", _model(0), {}, {})
    other = RepresentationModel(build_encoder("small_cnn"), n_foods=7, cfg=ModelConfig())
    with pytest.raises(CheckpointError, match="does not fit this model"):
        load_model_state(tmp_path / "ck", other)


def test_not_a_checkpoint_folder(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="not a checkpoint folder"):
        read_checkpoint(tmp_path)
    save_checkpoint(tmp_path / "ck", _model(0), {}, {})
    (tmp_path / "ck" / "checkpoint.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(CheckpointError, match="format"):
        read_checkpoint(tmp_path / "ck")


def test_no_optimizer_state_cannot_resume(tmp_path: Path) -> None:
    m = _model(0)
    save_checkpoint(tmp_path / "ck", m, {}, {})
    with pytest.raises(CheckpointError, match="cannot be resumed"):
        load_optimizer_state(tmp_path / "ck", torch.optim.AdamW(m.parameters()), read_checkpoint(tmp_path / "ck"))
