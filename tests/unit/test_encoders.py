"""Unit tests for policies.encoders: real ImageNet weights, shapes, weight-file errors, freezing."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
import torch
import torchvision
from safetensors.torch import save_file
from skimage import data
from torch import Tensor, nn
from torch.nn import functional

from policies.encoders import (
    ENCODER_KINDS,
    DinoV2Encoder,
    EfficientNetLite0Encoder,
    Encoder,
    EncoderWeightsError,
    ResNetEncoder,
    build_encoder,
)

torch.set_num_threads(1)

EGYPTIAN_CAT = 285
CAT_CLASSES = range(281, 286)  # tabby, tiger cat, Persian, Siamese, Egyptian cat
ESPRESSO = 967


def to_batch(image_hwc: npt.NDArray[np.uint8], size_px: int = 224) -> Tensor:
    """(H, W, 3) uint8 -> (1, 3, size, size) in [0, 1]: shorter side resized to size_px, centre crop."""
    x = torch.from_numpy(np.ascontiguousarray(image_hwc)).permute(2, 0, 1)[None].float() / 255.0
    h, w = x.shape[-2:]
    scale = size_px / min(h, w)
    size = (round(h * scale), round(w * scale))
    x = functional.interpolate(x, size=size, mode="bilinear", antialias=True, align_corners=False)
    top, left = (x.shape[-2] - size_px) // 2, (x.shape[-1] - size_px) // 2
    return x[..., top : top + size_px, left : left + size_px].clamp(0.0, 1.0)


@pytest.fixture(scope="module")
def lite0() -> EfficientNetLite0Encoder:
    return EfficientNetLite0Encoder(fine_tune=False)


@pytest.fixture()
def seeded() -> Iterator[None]:
    state = torch.random.get_rng_state()
    torch.manual_seed(0)
    yield
    torch.random.set_rng_state(state)


def save_resnet(tmp_path: Path, depth: int, name: str | None = None) -> tuple[Path, dict[str, Tensor]]:
    net = torchvision.models.resnet18() if depth == 18 else torchvision.models.resnet50()
    state = net.state_dict()
    path = tmp_path / (name or f"resnet{depth}.pth")
    torch.save(state, path)
    return path, state


# --- EfficientNet-Lite0 carries real ImageNet weights -------------------------------------------


def test_lite0_classifies_chelsea_as_egyptian_cat(lite0: EfficientNetLite0Encoder) -> None:
    # skimage's tabby photo: this pipeline gives 285 'Egyptian cat' (p ~ 0.39), then 282 'tiger cat' (~ 0.32).
    with torch.no_grad():
        probs = lite0.imagenet_logits(to_batch(data.chelsea())).softmax(dim=-1)[0]
    assert int(probs.argmax()) == EGYPTIAN_CAT
    assert float(probs[CAT_CLASSES.start : CAT_CLASSES.stop].sum()) > 0.8


def test_lite0_normalisation_is_tflite(lite0: EfficientNetLite0Encoder) -> None:
    # (255 x - 127) / 128 gives 'espresso' p ~ 0.94; ImageNet mean/std would give ~ 0.84, raw [0, 1] ~ 0.85.
    with torch.no_grad():
        probs = lite0.imagenet_logits(to_batch(data.coffee())).softmax(dim=-1)[0]
    assert int(probs.argmax()) == ESPRESSO
    assert float(probs[ESPRESSO]) > 0.9


def test_random_lite0_does_not_see_the_cat(seeded: None) -> None:
    random_net = EfficientNetLite0Encoder(random_init=True, fine_tune=False)
    with torch.no_grad():
        probs = random_net.imagenet_logits(to_batch(data.chelsea())).softmax(dim=-1)[0]
    assert int(probs.argmax()) != EGYPTIAN_CAT
    assert float(probs[CAT_CLASSES.start : CAT_CLASSES.stop].sum()) < 0.1


def test_lite0_features_are_the_pooled_last_stage(lite0: EfficientNetLite0Encoder) -> None:
    x = to_batch(data.chelsea(), 96)
    with torch.no_grad():
        feats = lite0(x)
        fmap = lite0.backbone.extract_features((x * 255 - 127) / 128)
    torch.testing.assert_close(feats, fmap.mean(dim=(2, 3)), rtol=1e-4, atol=1e-5)


# --- shapes and loading from a path ------------------------------------------------------------


@pytest.mark.parametrize("size_px", [64, 97])
def test_lite0_shape(lite0: EfficientNetLite0Encoder, size_px: int) -> None:
    with torch.no_grad():
        out = lite0(torch.rand(2, 3, size_px, size_px))
    assert lite0.out_dim == 1280 and lite0.name == "efficientnet_lite0" and lite0.input_size_px == 224
    assert out.shape == (2, 1280) and torch.isfinite(out).all()


def test_small_cnn_shape(seeded: None) -> None:
    enc = build_encoder("small_cnn")
    out = enc(torch.rand(3, 3, 96, 80))
    assert isinstance(enc, Encoder) and enc.name == "small_cnn"
    assert out.shape == (3, enc.out_dim) and 64 <= enc.out_dim <= 128


@pytest.mark.parametrize(("depth", "out_dim"), [(18, 512), (50, 2048)])
def test_resnet_loads_state_dict_from_path(tmp_path: Path, seeded: None, depth: int, out_dim: int) -> None:
    path, state = save_resnet(tmp_path, depth)
    enc = build_encoder(f"resnet{depth}", weights_path=path, fine_tune=False)
    assert enc.name == f"resnet{depth}" and enc.out_dim == out_dim
    torch.testing.assert_close(enc.backbone.state_dict()["conv1.weight"], state["conv1.weight"], rtol=0, atol=0)
    with torch.no_grad():
        out = enc(torch.rand(2, 3, 64, 64))
    assert out.shape == (2, out_dim)


def test_resnet_loads_safetensors(tmp_path: Path, seeded: None) -> None:
    _, state = save_resnet(tmp_path, 18)
    path = tmp_path / "resnet18.safetensors"
    save_file({k: v.contiguous() for k, v in state.items() if not k.startswith("fc.")}, str(path))
    enc = build_encoder("resnet18", weights_path=str(path))
    key = "layer4.1.bn2.running_var"
    torch.testing.assert_close(enc.backbone.state_dict()[key], state[key])


# --- weight-file errors ------------------------------------------------------------------------


def test_resnet_without_path_says_where_to_get_weights() -> None:
    with pytest.raises(EncoderWeightsError, match=r"resnet50-0676ba61\.pth") as info:
        build_encoder("resnet50")
    assert "weights_path" in str(info.value) and isinstance(info.value, ValueError)


@pytest.mark.parametrize("kind", ["resnet18", "efficientnet_lite0", "small_cnn"])
def test_missing_file_is_named(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "no_such_weights.pth"
    with pytest.raises(EncoderWeightsError, match="does not exist") as info:
        build_encoder(kind, weights_path=path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("suffix", [".pth", ".safetensors"])
def test_unreadable_file_is_named(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(b"this is not a checkpoint")
    with pytest.raises(EncoderWeightsError, match="not a") as info:
        build_encoder("resnet18", weights_path=path)
    assert str(path) in str(info.value)


def test_wrong_architecture_lists_keys(tmp_path: Path, seeded: None) -> None:
    path, _ = save_resnet(tmp_path, 18)
    with pytest.raises(EncoderWeightsError, match="does not match the resnet50 architecture") as info:
        build_encoder("resnet50", weights_path=path)
    message = str(info.value)
    assert str(path) in message and "missing keys" in message and "resnet50-0676ba61.pth" in message


def test_wrong_shape_names_the_tensor(tmp_path: Path, seeded: None) -> None:
    _, state = save_resnet(tmp_path, 18)
    state["conv1.weight"] = torch.zeros(64, 3, 5, 5)
    path = tmp_path / "bad_shape.pth"
    torch.save(state, path)
    expected = re.escape("conv1.weight: file (64, 3, 5, 5) vs model (64, 3, 7, 7)")
    with pytest.raises(EncoderWeightsError, match=expected) as info:
        build_encoder("resnet18", weights_path=path)
    assert str(path) in str(info.value)


def test_lite0_rejects_another_architecture(tmp_path: Path, seeded: None) -> None:
    path, _ = save_resnet(tmp_path, 18)
    with pytest.raises(EncoderWeightsError, match="efficientnet_lite0") as info:
        build_encoder("efficientnet_lite0", weights_path=path)
    assert str(path) in str(info.value)


def test_wrapped_and_prefixed_checkpoints_get_a_hint(tmp_path: Path, seeded: None) -> None:
    _, state = save_resnet(tmp_path, 18)
    wrapped, prefixed = tmp_path / "wrapped.pth", tmp_path / "prefixed.pth"
    torch.save({"state_dict": state, "epoch": 3}, wrapped)
    torch.save({f"module.{k}": v for k, v in state.items()}, prefixed)
    with pytest.raises(EncoderWeightsError, match="under 'state_dict'"):
        build_encoder("resnet18", weights_path=wrapped)
    with pytest.raises(EncoderWeightsError, match=re.escape("'module.' prefix")):
        build_encoder("resnet18", weights_path=prefixed)


def test_the_configs_encoder_kinds_are_the_encoders() -> None:
    """policies.config lists the kinds a YAML may name apart from the encoders (it imports no torch):
    the two lists agree, in order."""
    from typing import get_args

    from policies.config import EncoderKind

    assert list(get_args(EncoderKind)) == list(ENCODER_KINDS)


def test_unknown_kind_lists_valid_kinds() -> None:
    with pytest.raises(ValueError, match="unknown encoder kind 'vit'") as info:
        build_encoder("vit")
    assert all(kind in str(info.value) for kind in ENCODER_KINDS)


# --- DINOv2 from a file laid out as Meta's ---------------------------------------------------------


def meta_dinov2_state(dim: int, depth: int, registers: int = 0) -> dict[str, Tensor]:
    """A random state_dict with the key names and shapes of Meta's DINOv2 backbone files (hub
    ``dinov2_vit*14[_reg4]_pretrain.pth``: 518 px, 14 px patches, MLP ratio 4), written out here
    rather than taken from the encoder, so a renamed module fails the load."""
    g = torch.Generator().manual_seed(0)
    shapes: dict[str, tuple[int, ...]] = {
        "cls_token": (1, 1, dim),
        "pos_embed": (1, 37 * 37 + 1, dim),
        "mask_token": (1, dim),
        "patch_embed.proj.weight": (dim, 3, 14, 14),
        "patch_embed.proj.bias": (dim,),
        "norm.weight": (dim,),
        "norm.bias": (dim,),
    }
    if registers:
        shapes["register_tokens"] = (1, registers, dim)
    for i in range(depth):
        for name, shape in (
            ("norm1.weight", (dim,)), ("norm1.bias", (dim,)),
            ("attn.qkv.weight", (3 * dim, dim)), ("attn.qkv.bias", (3 * dim,)),
            ("attn.proj.weight", (dim, dim)), ("attn.proj.bias", (dim,)), ("ls1.gamma", (dim,)),
            ("norm2.weight", (dim,)), ("norm2.bias", (dim,)),
            ("mlp.fc1.weight", (4 * dim, dim)), ("mlp.fc1.bias", (4 * dim,)),
            ("mlp.fc2.weight", (dim, 4 * dim)), ("mlp.fc2.bias", (dim,)), ("ls2.gamma", (dim,)),
        ):  # fmt: skip
            shapes[f"blocks.{i}.{name}"] = shape
    return {k: 0.02 * torch.randn(v, generator=g) for k, v in shapes.items()}


def test_dinov2_loads_metas_layout_and_reads_the_class_and_patch_tokens(tmp_path: Path, seeded: None) -> None:
    state = meta_dinov2_state(384, 12)
    path = tmp_path / "dinov2_vits14_pretrain.pth"
    torch.save(state, path)
    enc = build_encoder("dinov2_vits14", weights_path=path, fine_tune=False)
    assert enc.name == "dinov2_vits14" and enc.out_dim == 768
    for key in ("pos_embed", "blocks.11.ls2.gamma", "mask_token"):
        torch.testing.assert_close(enc.backbone.state_dict()[key], state[key], rtol=0, atol=0)
    with torch.no_grad():
        out = enc(torch.rand(2, 3, 98, 98))  # 7 x 7 patches: the 37 x 37 positions interpolated
        odd = enc(torch.rand(1, 3, 100, 90))  # not a multiple of 14: resized to 98 x 84
    assert out.shape == (2, 768) and odd.shape == (1, 768) and torch.isfinite(out).all()
    # the patch part of the features is the mean of the normed patch tokens: a ViT with its
    # blocks removed leaves (patch embedding + position) normed, which is recomputed here
    vit = enc.backbone
    x = enc.normalize(torch.rand(1, 3, 518, 518))
    blocks, vit.blocks = vit.blocks, nn.ModuleList()
    with torch.no_grad():
        got = vit(x)
        tokens = vit.patch_embed.proj(x).flatten(2).transpose(1, 2) + state["pos_embed"][:, 1:]
        cls = state["cls_token"][:, 0] + state["pos_embed"][:, 0]
        want_cls = functional.layer_norm(cls, (384,), state["norm.weight"], state["norm.bias"], eps=1e-6)
        want_patch = functional.layer_norm(tokens, (384,), state["norm.weight"], state["norm.bias"], eps=1e-6)
    vit.blocks = blocks
    torch.testing.assert_close(got, torch.cat([want_cls, want_patch.mean(dim=1)], dim=1), rtol=1e-4, atol=1e-5)


def test_dinov2_attention_is_multi_head_attention(seeded: None) -> None:
    """A block's attention is torch's MultiheadAttention with the same [q; k; v] weights."""
    enc = DinoV2Encoder("dinov2_vits14", random_init=True)
    attn = enc.backbone.blocks[0].attn
    ref = nn.MultiheadAttention(384, 6, batch_first=True)
    with torch.no_grad():
        ref.in_proj_weight.copy_(attn.qkv.weight)
        ref.in_proj_bias.copy_(attn.qkv.bias)
        ref.out_proj.weight.copy_(attn.proj.weight)
        ref.out_proj.bias.copy_(attn.proj.bias)
        x = torch.randn(2, 17, 384)
        torch.testing.assert_close(attn(x), ref(x, x, x, need_weights=False)[0], rtol=1e-4, atol=1e-5)


def test_dinov2_errors_name_the_file_and_the_register_kind(tmp_path: Path, seeded: None) -> None:
    with pytest.raises(EncoderWeightsError, match=r"dinov2_vitb14_pretrain\.pth") as info:
        build_encoder("dinov2_vitb14")
    assert "dl.fbaipublicfiles.com/dinov2" in str(info.value)
    plain = tmp_path / "plain.pth"
    torch.save(meta_dinov2_state(384, 12), plain)
    with pytest.raises(EncoderWeightsError, match="missing keys") as info:
        build_encoder("dinov2_vits14_reg", weights_path=plain)
    assert "register_tokens" in str(info.value) and "_reg" in str(info.value)
    with pytest.raises(EncoderWeightsError, match="shape mismatches"):
        build_encoder("dinov2_vitb14", weights_path=plain)  # ViT-S weights for a ViT-B
    reg = tmp_path / "reg.safetensors"
    save_file(meta_dinov2_state(384, 12, registers=4), str(reg))
    enc = build_encoder("dinov2_vits14_reg", weights_path=reg)
    with torch.no_grad():
        assert enc(torch.rand(1, 3, 56, 56)).shape == (1, 768)


# --- frozen vs fine-tuned ----------------------------------------------------------------------


class Head(nn.Module):
    def __init__(self, encoder: Encoder) -> None:
        super().__init__()
        self.encoder = encoder
        self.fc = nn.Linear(encoder.out_dim, 3)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc(self.encoder(x))


def bn_stats(module: nn.Module) -> list[Tensor]:
    bns = [m for m in module.modules() if isinstance(m, nn.BatchNorm2d)]
    return [b.clone() for m in bns for b in (m.running_mean, m.running_var) if b is not None]


def make(kind: str) -> Encoder:
    if kind == "resnet18":
        return ResNetEncoder(18, random_init=True)
    if kind == "efficientnet_lite0":
        return EfficientNetLite0Encoder()
    if kind.startswith("dinov2"):
        return DinoV2Encoder(kind, random_init=True)
    return build_encoder(kind)


@pytest.mark.parametrize("kind", ["resnet18", "efficientnet_lite0", "dinov2_vits14", "small_cnn"])
def test_frozen_encoder_gets_no_grads_and_keeps_bn_stats(seeded: None, kind: str) -> None:
    enc = make(kind)
    enc.set_trainable(False)
    model = Head(enc).train()
    assert not enc.fine_tune and not enc.training
    assert all(not m.training for m in enc.modules())
    assert not any(p.requires_grad for p in enc.parameters())
    before = bn_stats(enc)
    model(torch.rand(4, 3, 64, 64)).square().mean().backward()
    assert all(p.grad is None for p in enc.parameters())
    assert model.fc.weight.grad is not None
    for b, a in zip(before, bn_stats(enc), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


@pytest.mark.parametrize("kind", ["resnet18", "efficientnet_lite0", "dinov2_vits14_reg", "small_cnn"])
def test_fine_tuned_encoder_gets_grads(seeded: None, kind: str) -> None:
    enc = make(kind)
    model = Head(enc).train()
    assert enc.fine_tune and enc.training
    before = bn_stats(enc)
    model(torch.rand(4, 3, 64, 64)).square().mean().backward()
    params = list(enc.parameters())
    assert params and all(p.requires_grad and p.grad is not None for p in params)
    if before:  # BatchNorm in train mode updates its running statistics
        assert any(not torch.equal(a, b) for a, b in zip(before, bn_stats(enc), strict=True))


def test_unfreezing_follows_the_parents_mode(seeded: None) -> None:
    enc = build_encoder("small_cnn", fine_tune=False)
    model = Head(enc).train()
    assert not enc.training
    enc.set_trainable(True)
    assert enc.training and all(p.requires_grad for p in enc.parameters())
    model.eval()
    enc.set_trainable(False)
    enc.set_trainable(True)
    assert not enc.training


# --- input checks and module boundaries --------------------------------------------------------


def test_inputs_are_checked(seeded: None) -> None:
    enc = build_encoder("small_cnn")
    with pytest.raises(TypeError, match=re.escape("images.float()")):
        enc(torch.zeros(1, 3, 32, 32, dtype=torch.uint8))
    with pytest.raises(ValueError, match="permute"):
        enc(torch.rand(1, 32, 32, 3))
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        enc(torch.rand(1, 3, 32, 32) * 255)

