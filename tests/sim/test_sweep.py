"""imrl-sweep configs/sweep/tiny.yaml on tiny rendered data: 3 variants (one the Vis baseline) trained into their own
folders and evaluated beside the expert; a rerun redoes nothing; a run whose config is bad is
reported once with exit code 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torchvision  # noqa: F401  before the renders below: its triton import segfaults after EGL rendering
import yaml

from imrl_ctrl.cli.food_images import main as food_images_main
from imrl_ctrl.cli.record import main as record_main
from imrl_ctrl.cli.sweep import main as sweep_main
from imrl_ctrl.config import CONFIG_ROOT
from imrl_ctrl.eval_store import EPISODES_FILE

pytestmark = pytest.mark.sim
TINY = CONFIG_ROOT / "sweep" / "tiny.yaml"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The data tiny.yaml names (data/food_images.hdf5, data/demos.hdf5), rendered small."""
    d = tmp_path_factory.mktemp("sweep")
    (d / "fi.yaml").write_text(
        "foods: [cereal, water]\nbowls: [white_circular]\nfill_fractions: [0.3, 0.6]\n"
        "views_per_scene: 2\nsize_px: 32\nholdout_fraction: 0.5\n"
    )
    (d / "rec.yaml").write_text("foods: [cereal]\ndemos_per_food: 1\nrender_size_px: 48\n")
    assert food_images_main(["--config", str(d / "fi.yaml"), "--out", str(d / "data" / "food_images.hdf5")]) == 0
    assert record_main(["--config", str(d / "rec.yaml"), "--out", str(d / "data" / "demos.hdf5")]) == 0
    return d


def test_a_sweep_trains_every_run_once_then_evaluates_them(
    workdir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(workdir)
    assert sweep_main([str(TINY), "--workers", "2"]) == 0
    out = Path("runs/sweep-tiny")
    runs = json.loads((out / "sweep.json").read_text())["runs"]
    assert [(r["variant"], r["seed"], r["finished"]) for r in runs] == [
        ("full", 0, True), ("no_temporal", 0, True), ("vis", 0, True)]
    for r in runs[:2]:
        assert Path(r["policy"], "model.safetensors").is_file() and Path(r["folder"], "train.log").is_file()
        assert r["train_s"]["total_s"] > 0 and r["trained_now_s"] >= r["train_s"]["total_s"]
    vis = json.loads(Path(runs[2]["policy"], "checkpoint.json").read_text())["config"]  # a primitive: no tensors
    assert vis["kind"] == "vis-primitive" and runs[2]["policy"].endswith("vis/seed-0/policy")
    recs = [json.loads(line) for line in (out / "eval" / EPISODES_FILE).read_text().splitlines()]
    assert sorted(r["policy"] for r in recs) == sorted([r["policy"] for r in runs] + ["expert"])
    summary = json.loads((out / "eval" / "eval.json").read_text())
    assert summary["config"]["ablations"] == [runs[1]["policy"]]  # no_temporal, listed last
    specs = [p["spec"] for p in summary["policies"]]
    assert specs == [runs[0]["policy"], runs[2]["policy"], "expert", runs[1]["policy"]]
    assert (out / "eval" / "fig4.png").read_bytes()[:4] == b"\x89PNG"
    stamp = [Path(r["policy"], "checkpoint.json").stat().st_mtime_ns for r in runs]
    capsys.readouterr()
    assert sweep_main([str(TINY)]) == 0  # nothing is redone
    io = capsys.readouterr().out
    assert "3 finished (kept), 0 to train" in io and "reusing 4 finished episodes" in io
    assert [Path(r["policy"], "checkpoint.json").stat().st_mtime_ns for r in runs] == stamp
    assert sweep_main([str(TINY), "--train-only", "--variants", "vis"]) == 0  # adds to sweep.json, never shortens it
    again = json.loads((out / "sweep.json").read_text())["runs"]
    assert [(r["variant"], r["trained_now_s"]) for r in again] == [("vis", None), ("full", None), ("no_temporal", None)]
    assert [r["train_s"] for r in again[1:]] == [r["train_s"] for r in runs[:2]]


def test_a_bad_run_config_is_reported_once_with_exit_code_2(
    workdir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(workdir)
    cfg = yaml.safe_load(TINY.read_text())
    cfg.update(out="runs/bad", variants=[{"name": "typo", "set": {"representation.optim.epochz": 1}}])
    del cfg["eval"]["ablations"]  # its variant is gone
    Path("bad.yaml").write_text(yaml.safe_dump(cfg))
    assert sweep_main(["bad.yaml"]) == 2
    err = capsys.readouterr().err
    assert err.count("imrl-sweep: error: run typo/seed-0: imrl-train exited with 2") == 1 and "epochz" in err


def test_a_sweep_stops_before_keeping_a_run_trained_on_an_earlier_recording(
    workdir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "demos.hdf5").write_bytes((workdir / "data" / "demos.hdf5").read_bytes())
    monkeypatch.chdir(tmp_path)
    cfg = yaml.safe_load(TINY.read_text())
    cfg.update(out="runs/vis-only", variants=[{"name": "vis", "stage": "vis"}], eval=None)
    Path("vis.yaml").write_text(yaml.safe_dump(cfg))
    assert sweep_main(["vis.yaml"]) == 0
    folder = Path("runs/vis-only/vis/seed-0")
    recorded = json.loads((folder / "inputs.json").read_text())["files"]
    assert [f["path"] for f in recorded] == ["data/demos.hdf5"] and len(recorded[0]["sha256"]) == 64
    stamp = (folder / "policy" / "checkpoint.json").stat().st_mtime_ns
    assert sweep_main(["vis.yaml"]) == 0 and "1 finished (kept)" in capsys.readouterr().out  # same data: kept
    (tmp_path / "rec.yaml").write_text("foods: [water]\ndemos_per_food: 1\nrender_size_px: 48\n")
    assert record_main(["--config", "rec.yaml", "--out", "data/demos.hdf5", "--overwrite"]) == 0  # a new recording
    capsys.readouterr()
    assert sweep_main(["vis.yaml"]) == 2
    err = capsys.readouterr().err
    assert "run vis/seed-0:" in err and "data/demos.hdf5 has changed since the run read it" in err
    assert f"move {folder} away" in err
    assert (folder / "policy" / "checkpoint.json").stat().st_mtime_ns == stamp  # nothing retrained or lost
