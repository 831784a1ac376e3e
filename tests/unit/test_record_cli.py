"""imrl-record and imrl-run --record error paths: one line on stderr and exit code 2, before any
simulation; an existing output file is never touched without --overwrite."""

from __future__ import annotations

from pathlib import Path

import pytest

from imrl_ctrl.cli.record import main as record_main
from imrl_ctrl.cli.record import plan_demos
from imrl_ctrl.cli.run import main as run_main
from imrl_ctrl.config import RecordConfig, load_record


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)


def _fails(main, argv: list[str], capsys: pytest.CaptureFixture[str], prog: str = "imrl-record") -> str:  # type: ignore[no-untyped-def]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith(f"{prog}: error: ")
    assert len(err.strip().splitlines()) == 1
    assert not Path("data").exists() and not Path("runs").exists()
    return err


def _config(tmp_path: Path, text: str) -> str:
    p = tmp_path / "rec.yaml"
    p.write_text(text)
    return str(p)


def test_unknown_key_names_it_and_the_valid_ones(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(record_main, ["--config", _config(tmp_path, "demos_per_fod: 3\n")], capsys)
    assert "'demos_per_fod'" in err and "demos_per_food" in err and "valid keys" in err


def test_unknown_food_lists_the_valid_ones(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(record_main, ["--config", _config(tmp_path, "foods: [cereal, pasta]\n")], capsys)
    assert "pasta" in err and "jello" in err


@pytest.mark.parametrize("text", ["fill_range: [0.7, 0.3]\n", "fill_range: [0.0, 0.5]\n", "foods: [water, water]\n"])
def test_bad_values(tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str]) -> None:
    _fails(record_main, ["--config", _config(tmp_path, text)], capsys)


def test_unknown_config_name(capsys: pytest.CaptureFixture[str]) -> None:
    assert "valid names: default" in _fails(record_main, ["--config", "paper"], capsys)


def test_a_missing_policy_folder_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "no such checkpoint folder" in _fails(record_main, ["--policy", str(tmp_path / "p")], capsys)


def test_an_existing_output_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demos.hdf5"
    out.write_bytes(b"old")
    err = _fails(record_main, ["--out", str(out), "--smoke"], capsys)
    assert "exists" in err and "--overwrite" in err
    assert out.read_bytes() == b"old"


def test_imrl_run_record_refuses_an_existing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demos.hdf5"
    out.write_bytes(b"old")
    err = _fails(run_main, ["--record", str(out), "--no-images"], capsys, prog="imrl-run")
    assert "--overwrite" in err and out.read_bytes() == b"old"
    assert "--record" in _fails(run_main, ["--overwrite"], capsys, prog="imrl-run")


def test_the_default_set_is_the_papers() -> None:
    cfg = load_record("default")
    plans = plan_demos(cfg)
    assert cfg.bowl == "white_circular" and len(plans) == 30
    assert {f: sum(p.food == f for p in plans) for f in cfg.foods} == {"cereal": 10, "jello": 10, "water": 10}
    assert [p.food for p in plans[:4]] == ["cereal", "jello", "water", "cereal"]  # interleaved
    assert len({p.seed for p in plans}) == 30
    assert plans[4].seed == cfg.demo_seed(1, 1) == 1_001
    assert all(0.35 <= p.fill_fraction <= 0.7 for p in plans)
    assert plan_demos(RecordConfig(seed=1))[0].seed == 1_000_000
    assert [p.fill_fraction for p in plans] == [p.fill_fraction for p in plan_demos(load_record("default"))]


def test_ctrl_c_keeps_the_finished_demos(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The loop without a simulation: a fake run_scoops drives the recorder; Ctrl-C in the third demo."""
    from types import SimpleNamespace

    from test_demo_files import _Counting, _obs  # type: ignore[import-not-found]

    import imrl_ctrl.episode
    from imrl_ctrl.cli import record as record_cli
    from policies.demos import DemoFile

    calls: list[float] = []

    def fake_run_scoops(cfg, bowl, food, robot, policy, telemetry, **kw):  # type: ignore[no-untyped-def]
        assert kw["masks"] is True and policy.needs_frames
        calls.append(cfg.fill_fraction)
        if len(calls) == 3:
            raise KeyboardInterrupt
        policy.reset(seed=cfg.seed)
        for k in range(6):
            policy.act(_obs(0.1 * k))
        scoop = SimpleNamespace(success=len(calls) == 1, outcome="success" if len(calls) == 1 else "spilled")
        scoop.scooped_count = 2
        kw["on_scoop"](scoop, 0.6)  # as run_scoops does once a scoop is scored
        return SimpleNamespace(scoops=[scoop], fault=None)

    monkeypatch.setattr(imrl_ctrl.episode, "run_scoops", fake_run_scoops)
    real = record_cli.make_policy
    monkeypatch.setattr(record_cli, "make_policy", lambda *a, **k: (_Counting(), real(*a, **k)[1]))
    out = tmp_path / "d.hdf5"
    assert record_cli.main(["--out", str(out)]) == 130
    io = capsys.readouterr()
    assert "interrupted" in io.err and "2 finished demos" in io.err
    assert "total" in io.out and "samples" in io.out
    plans = plan_demos(load_record("default"))
    assert calls == [p.fill_fraction for p in plans[:3]]
    with DemoFile(out) as f:
        assert f.demos() == ["demo_0", "demo_1"] and f.demos("success") == ["demo_0"]
        assert [f.demo_attrs(n)["food"] for n in f.demos()] == ["jello", "jello"]  # the fake observation's food
        assert [f.demo_attrs(n)["seed"] for n in f.demos()] == [plans[0].seed, plans[1].seed]
        assert f.demo("demo_0").num_samples == 3
