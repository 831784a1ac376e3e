"""The representation stage end to end on real renders and recordings: imrl-train --smoke, resume
reproducibility, held-out metrics, imrl-fig3, and the CLI's errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from imrl_ctrl.cli.fig3 import main as fig3_main
from imrl_ctrl.cli.train import main as train_main
from policies.train import build_model, load_trained

pytestmark = pytest.mark.sim
torch.set_num_threads(1)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """imrl-train --smoke: renders its own food images and 3 demos, trains EfficientNet-Lite0. In a
    process of its own, as a user runs it: rendering (EGL) before torchvision was loaded crashed
    the command (SIGSEGV), which a test in this process, where torch is loaded first, never saw."""
    out = tmp_path_factory.mktemp("smoke") / "run"
    cmd = [sys.executable, "-c", "import sys; from imrl_ctrl.cli.train import main; sys.exit(main(sys.argv[1:]))",
           "--stage", "representation", "--smoke", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, f"imrl-train --smoke exited {proc.returncode}: {proc.stderr[-2000:]}"
    return out


def _small(out: Path, data: Path, *extra: str) -> list[str]:
    return [
        "--stage", "representation", "--out", str(out),
        "--set", f"data.food_images={data / 'food_images.hdf5'}", "--set", f"data.demos={data / 'demos.hdf5'}",
        "--set", "encoder.kind=small_cnn", "--set", "encoder.input_size_px=48",
        "--set", "optim.steps_per_epoch=3", "--set", "optim.images_per_property=3",
        "--set", "optim.sequences_per_batch=2", *extra,
    ]  # fmt: skip


def test_smoke_trains_every_term_and_reports_heldout_metrics(smoke_run: Path) -> None:
    summary = json.loads((smoke_run / "summary.json").read_text())
    assert summary["config"]["encoder"]["kind"] == "efficientnet_lite0"
    last = summary["final"]
    for term in ("ce", "triplet", "temporal", "fullness"):
        assert last[term] >= 0.0
    # the 3 smoke demos have no valid split: frame order is reported on the training demos
    for k in ("heldout_food_acc", "heldout_property_knn_acc", "train_frame_order_acc"):
        assert 0.0 <= last[k] <= 1.0
    assert 0.0 <= last["heldout_fullness_mae"] <= 1.0
    header = (smoke_run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"epoch", "loss", "ce", "triplet", "temporal", "fullness"} <= set(header)
    files = sorted(p.name for p in (smoke_run / "checkpoints" / "last").iterdir())
    assert files == ["checkpoint.json", "model.safetensors", "optimizer.safetensors"]


def test_checkpoint_loads_the_trained_weights(smoke_run: Path) -> None:
    """The loaded model holds exactly the tensors the training wrote (not a fresh initialization),
    and its outputs differ from an untrained model's of the same architecture."""
    folder = smoke_run / "checkpoints" / "last"
    a, cfg, doc = load_trained(folder)
    saved = load_file(str(folder / "model.safetensors"))
    state = a.state_dict()
    assert saved and set(saved) <= set(state)
    for k, v in saved.items():
        assert torch.equal(state[k].to(v.dtype), v), k
    fresh = build_model(cfg, len(doc["config"]["foods"]), architecture_only=True).eval()
    x = torch.rand(2, 3, cfg.encoder.input_size_px, cfg.encoder.input_size_px)
    with torch.no_grad():
        za, zf = a.represent(x, torch.zeros(2, 2)), fresh.represent(x, torch.zeros(2, 2))
    assert za.shape == (2, a.z_dim)
    assert not torch.allclose(za, zf)


def test_resume_continues_exactly_as_an_uninterrupted_run(smoke_run: Path, tmp_path: Path) -> None:
    data = smoke_run / "smoke_data"
    assert train_main(_small(tmp_path / "straight", data, "--set", "optim.epochs=2")) == 0
    assert train_main(_small(tmp_path / "split", data, "--set", "optim.epochs=1")) == 0
    # asked again without --resume: refused (nothing is overwritten)
    assert train_main(_small(tmp_path / "split", data, "--set", "optim.epochs=2")) == 2
    # resumed with more epochs: continues from epoch 1, exactly as the uninterrupted run
    assert train_main(_small(tmp_path / "split", data, "--set", "optim.epochs=2", "--resume")) == 0
    a = load_file(str(tmp_path / "straight" / "checkpoints" / "last" / "model.safetensors"))
    b = load_file(str(tmp_path / "split" / "checkpoints" / "last" / "model.safetensors"))
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    hist = json.loads((tmp_path / "split" / "summary.json").read_text())["history"]
    assert [row["epoch"] for row in hist] == [1, 2]
    # another config cannot resume it
    assert train_main(_small(tmp_path / "split", data, "--set", "optim.epochs=3", "--set", "optim.lr=0.1",
                             "--resume")) == 2


def test_fig3_writes_png_and_numbers(smoke_run: Path, tmp_path: Path) -> None:
    data = smoke_run / "smoke_data"
    off = ["--set", "losses.temporal.enabled=false", "--set", "losses.fullness.enabled=false",
           "--set", "optim.epochs=1"]
    assert train_main(_small(tmp_path / "b", data, *off, "--set", "losses.triplet.enabled=false")) == 0
    assert train_main(_small(tmp_path / "c", data, *off)) == 0
    out = tmp_path / "fig"
    rc = fig3_main(["--visual", str(tmp_path / "b" / "checkpoints" / "last"),
                    "--visual-physical", str(tmp_path / "c" / "checkpoints" / "last"),
                    "--data", str(data / "food_images.hdf5"), "--out", str(out)])
    assert rc == 0
    assert (out / "fig3.png").stat().st_size > 10_000
    report = json.loads((out / "fig3.json").read_text())
    assert len(report["panels"]) == 3
    for scores in report["panels"].values():
        assert 0.0 <= scores["property_knn_acc"] <= 1.0 and 0.0 <= scores["food_knn_acc"] <= 1.0
        assert -1.0 <= scores["property_silhouette"] <= 1.0


def test_train_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = ["--stage", "representation", "--out", str(tmp_path / "x")]
    assert train_main([*base, "--set", "data.food_images=" + str(tmp_path / "none.hdf5")]) == 2
    assert "imrl-food-images" in capsys.readouterr().err
    assert train_main([*base, "--set", "optim.epochz=3"]) == 2
    assert "unknown key 'optim.epochz'" in capsys.readouterr().err
    assert train_main([*base, "--set", "noequals"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert train_main([*base, str(tmp_path / "missing.yaml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert fig3_main(["--visual", str(tmp_path), "--visual-physical", str(tmp_path),
                      "--data", str(tmp_path / "none.hdf5")]) == 2
