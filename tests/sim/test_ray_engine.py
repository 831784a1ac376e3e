"""imrl-eval --engine ray on a local Ray cluster of 2 CPUs that this module starts and stops: the
same records as the local engine, a worker killed mid-episode (a real SIGKILL) retried with every
episode recorded exactly once, an interrupted run resumed from its store, and a bad config
reported once with exit code 2 (not retried); imrl-food-images on Ray writes the local engine's file."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import ray

from imrl_ctrl.cli.eval import main
from imrl_ctrl.eval_store import EPISODES_FILE
from imrl_ctrl.ray_engine import KILL_ONCE_ENV

pytestmark = pytest.mark.sim

SMOKE = ["--smoke", "--policy", "expert"]
RAY = ["--engine", "ray"]
TIMING = ("act_ms_p50", "act_ms_p99", "wall_seconds")  # wall-clock measurements: not reproducible


def _records(out: Path) -> list[dict[str, Any]]:
    """The records minus their wall-clock fields, in a fixed order."""
    recs = [json.loads(line) for line in (out / EPISODES_FILE).read_text().splitlines()]
    return sorted(({k: v for k, v in r.items() if k not in TIMING} for r in recs), key=lambda r: json.dumps(r))


def _keys(out: Path) -> list[tuple[Any, ...]]:
    return sorted((r["condition"], r["episode"], r["policy"]) for r in _records(out))


@pytest.fixture(scope="module")
def cluster() -> Iterator[None]:
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def local(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local") / "smoke"
    assert main([*SMOKE, "--workers", "1", "--out", str(out)]) == 0
    return out


def test_ray_gives_the_local_engines_records(cluster: None, local: Path, tmp_path: Path) -> None:
    out = tmp_path / "ray"
    assert main([*SMOKE, *RAY, "--workers", "2", "--out", str(out)]) == 0
    assert _records(out) == _records(local) and len(_records(out)) == 3


def test_an_interrupted_ray_run_resumes_from_its_store(
    cluster: None, local: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "resumed"
    out.mkdir()
    lines = (local / EPISODES_FILE).read_text().splitlines(keepends=True)
    (out / EPISODES_FILE).write_text(lines[0] + lines[1][:40])  # one episode finished, one torn mid-write
    assert main([*SMOKE, *RAY, "--out", str(out)]) == 0
    assert "reusing 1 finished episode" in capsys.readouterr().out
    assert _records(out) == _records(local)


def test_a_worker_killed_mid_episode_is_retried_and_each_episode_recorded_once(
    cluster: None, local: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    marker = tmp_path / "killed.pid"
    monkeypatch.setenv(KILL_ONCE_ENV, str(marker))
    out = tmp_path / "killed"
    assert main([*SMOKE, *RAY, "--only", "seen", "unseen", "--out", str(out)]) == 0
    pid = int(marker.read_text())  # the worker that started first was SIGKILLed one second into its episode
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert _keys(out) == [("seen/white_circular/cereal", 0, "expert"), ("unseen/small_blue_circular/rice", 0, "expert")]
    assert _records(out) == [r for r in _records(local) if r["group"] != "afs"]


def test_a_bad_config_is_reported_once_with_exit_code_2(
    cluster: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "bad.yaml"  # valid YAML, but no particle fits: every episode's scene fails to build
    cfg.write_text(
        "policies: [expert]\nfill_fraction: 0.001\nseen: {bowls: [white_circular], foods: [cereal], episodes: 2}\n"
    )
    assert main(["--config", str(cfg), *RAY, "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert err.count("too low for particles") == 1 and "imrl-eval: error: fill_fraction 0.001" in err
    assert (tmp_path / "bad" / EPISODES_FILE).read_text() == ""


def test_ray_food_images_are_the_local_engines(cluster: None, tmp_path: Path) -> None:
    """Scenes finish in any order on Ray; the driver writes them in scene order: the same file."""
    import h5py
    import numpy as np

    from imrl_ctrl.cli.food_images import main as food_images_main

    cfg = tmp_path / "fi.yaml"
    cfg.write_text(
        "foods: [cereal, water]\nbowls: [white_circular]\nfill_fractions: [0.3, 0.6]\nviews_per_scene: 1\nsize_px: 32\n"
    )
    files = {engine: tmp_path / f"{engine}.hdf5" for engine in ("local", "ray")}
    for engine, out in files.items():  # 2 local workers: no EGL rendering here (a later torchvision import crashes)
        assert food_images_main(["--config", str(cfg), "--out", str(out), "--engine", engine, "--workers", "2"]) == 0
    with h5py.File(files["local"]) as a, h5py.File(files["ray"]) as b:
        assert sorted(a) == sorted(b) and dict(a.attrs) == dict(b.attrs) and a["images"].shape[0] == 4
        for name in a:
            assert np.array_equal(a[name][()], b[name][()]), name
