"""imrl-run error paths: each returns (or exits) with code 2 before any simulation starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from imrl_ctrl.cli.run import main
from imrl_ctrl.config import available


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Run in a temp folder: a test that wrongly got past the checks would write runs/ there."""
    monkeypatch.chdir(tmp_path)


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("imrl-run: error: ")
    assert len(err.strip().splitlines()) == 1  # one line, no traceback
    assert not Path("runs").exists()
    return err


def test_unknown_bowl_lists_valid_bowls(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(["--bowl", "soup_plate", "--no-images"], capsys)
    assert "soup_plate" in err
    assert all(name in err for name in available("bowls"))


def test_unknown_food_lists_valid_foods(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(["--food", "pasta"], capsys)
    assert "pasta" in err and "cereal" in err


@pytest.mark.parametrize("fill", ["1.5", "0", "-0.2"])
def test_bad_fill_names_fill_fraction(fill: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert "fill_fraction" in _fails(["--fill", fill], capsys)


def test_zero_scoops(capsys: pytest.CaptureFixture[str]) -> None:
    assert "scoops" in _fails(["--scoops", "0"], capsys)


def test_missing_policy_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(["--policy", str(tmp_path / "missing")], capsys)
    assert "no such checkpoint folder" in err and "'expert'" in err and "'bundled'" in err


def test_a_file_that_is_no_policy_folder_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ckpt = tmp_path / "policy.pt"
    ckpt.write_bytes(b"\0")
    assert "not a checkpoint folder" in _fails(["--policy", str(ckpt)], capsys)


def test_unknown_backend_is_an_argparse_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--backend", "rtde"])
    assert exc.value.code == 2
    assert "rtde" in capsys.readouterr().err


def test_run_config_with_an_unknown_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "myrun.yaml"
    cfg.write_text("bowl: white_circular\nscoopz: 3\n")
    err = _fails(["--config", str(cfg)], capsys)
    assert "'scoopz'" in err and "valid keys" in err and "scoops" in err


def test_run_config_that_does_not_exist(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "does not exist" in _fails(["--config", str(tmp_path / "nope.yaml")], capsys)


def test_unknown_robot_in_run_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "myrun.yaml"
    cfg.write_text("robot: ur5e\n")
    err = _fails(["--config", str(cfg)], capsys)
    assert "ur5e" in err and "ur3e" in err


def test_fill_too_low_for_any_particle_is_a_usage_error(tmp_path, capsys) -> None:
    from imrl_ctrl.cli.run import main as run_main

    rc = run_main(["--backend", "sim", "--policy", "expert", "--fill", "0.02", "--scoops", "1", "--no-images",
                   "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "too low" in err and "raise the fill" in err


def test_unknown_safety_config_lists_valid_ones(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(["--safety", "nope", "--no-images"], capsys)
    assert "nope" in err and "default" in err


def test_bad_safety_file_names_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "s.yaml"
    bad.write_text("watchdog:\n  hold_after_s: 2.0\n  stop_after_s: 1.0\n")
    err = _fails(["--safety", str(bad), "--no-images"], capsys)
    assert "stop_after_s" in err
