"""imrl-train's stage and config errors: exit code 2 with one line naming the fix, before training."""

from __future__ import annotations

from pathlib import Path

import pytest

from imrl_ctrl.cli.train import main


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("imrl-train: error: ") and len(err.strip().splitlines()) == 1
    return err


def test_bc_stage_needs_a_representation(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "bc.representation_checkpoint" in _fails(["--stage", "bc", "--out", str(tmp_path / "o")], capsys)


def test_export_needs_a_policy_stage(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(["--stage", "representation", "--export", str(tmp_path / "p"), "--out", str(tmp_path / "o")], capsys)
    assert "--stage all or bc" in err
    assert "--export DIR" in _fails(["--overwrite", "--out", str(tmp_path / "o")], capsys)


def test_a_flat_representation_config_cannot_train_bc(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(["representation", "--out", str(tmp_path / "o")], capsys)
    assert "representation-only config" in err and "--stage representation" in err


def test_unknown_bc_key_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(["--set", "bc.optim.epochz=3", "--out", str(tmp_path / "o")], capsys)
    assert "bc.optim.epochz" in err


def test_a_folder_without_a_representation_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rep = tmp_path / "rep"
    rep.mkdir()
    err = _fails(["--stage", "bc", "--set", f"bc.representation_checkpoint={rep}", "--out", str(tmp_path / "o")],
                 capsys)
    assert "not a checkpoint folder" in err


def test_missing_demos_file_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from policies.checkpoint import save_checkpoint
    from policies.config import RepresentationTrainConfig
    from policies.train import build_model

    cfg = RepresentationTrainConfig.model_validate({"encoder": {"kind": "small_cnn", "input_size_px": 32}})
    rep = save_checkpoint(tmp_path / "rep", build_model(cfg, 2),
                          {"train": cfg.model_dump(mode="json"), "foods": ["a", "b"]}, {"epoch": 0, "history": []})
    missing = tmp_path / "none.hdf5"
    err = _fails(["--stage", "bc", "--set", f"bc.representation_checkpoint={rep}", "--set", f"bc.data.demos={missing}",
                  "--out", str(tmp_path / "o")], capsys)
    assert str(missing) in err and "imrl-record" in err
    assert not (tmp_path / "o" / "policy").exists()


def test_resume_refuses_a_folder_trained_on_other_data(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from imrl_ctrl.provenance import write_inputs

    demos, out = tmp_path / "demos.hdf5", tmp_path / "o"
    demos.write_bytes(b"the recording the run read")
    write_inputs(out, [demos])
    demos.write_bytes(b"a later recording")
    err = _fails(["--stage", "vis", "--set", f"bc.data.demos={demos}", "--out", str(out), "--resume"], capsys)
    assert "--resume:" in err and f"{demos} has changed since the run read it" in err and "move" in err
    assert not (out / "policy").exists()


def test_the_bundled_policy_was_trained_by_the_shipped_config() -> None:
    """The README's from-scratch command (imrl-train with configs/policy/imrl.yaml) makes the bundled
    policy: its checkpoint records exactly that config, both stages, and no older representation."""
    import json

    from imrl_ctrl.config import CONFIG_ROOT, read_yaml
    from policies.config import PolicyTrainConfig
    from policies.runtime import BUNDLED_POLICY

    shipped = PolicyTrainConfig.model_validate(read_yaml(CONFIG_ROOT / "policy" / "imrl.yaml")[1])
    doc = json.loads((BUNDLED_POLICY / "checkpoint.json").read_text())["config"]
    # read as the runtime reads it: an option added since the checkpoint was written takes its default
    stored = PolicyTrainConfig.model_validate({"representation": doc["representation"], "bc": doc["bc"]})
    assert stored.representation.model_dump(mode="json") == shipped.representation.model_dump(mode="json")
    assert stored.bc.model_dump(mode="json") == shipped.bc.model_dump(mode="json")
    assert doc["bc"]["representation_checkpoint"] is None  # the representation its own run trained
