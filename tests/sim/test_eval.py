"""imrl-eval closed loop: a tiny real matrix with the expert (one seen and one unseen episode and a
2-scoop AFS run); its files agree with each other, a rerun reuses everything, and the same seed
gives the same episode whatever the matrix around it and the number of workers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from imrl_ctrl.cli.eval import main
from imrl_ctrl.eval_store import EPISODES_FILE

pytestmark = pytest.mark.sim

SMOKE = ["--smoke", "--policy", "expert"]
TIMING = ("act_ms_p50", "act_ms_p99", "wall_seconds")  # wall-clock measurements: not reproducible


def _lines(out: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (out / EPISODES_FILE).read_text().splitlines()]


def _outcome(rec: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in rec.items() if k not in TIMING}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("eval") / "smoke"
    assert main([*SMOKE, "--workers", "1", "--out", str(out)]) == 0
    return out


def test_the_files_agree(smoke: Path) -> None:
    recs = _lines(smoke)
    assert sorted((r["group"], r["planned_scoops"], len(r["scoops"])) for r in recs) == [
        ("afs", 2, 2),
        ("seen", 1, 1),
        ("unseen", 1, 1),
    ]
    summary = json.loads((smoke / "eval.json").read_text())
    assert summary["episodes"] == {"planned": 3, "finished": 3, "reused": 0, "run_now": 3} and summary["complete"]
    by_group = {r["group"]: r for r in recs}
    for cell in summary["cells"]:
        rec = by_group[cell["group"]]
        scoops = rec["scoops"]
        assert cell["episodes"] == 1 and cell["scoops"] == len(scoops) == cell["planned_scoops"]
        assert 0.0 <= cell["sur"] <= 1.0 and 0.0 <= cell["sfr"] <= 1.0
        assert cell["sur"] == pytest.approx(sum(s["success"] for s in scoops) / len(scoops))
        assert cell["afs_per_scoop"] == pytest.approx(sum(s["scooped_fraction"] for s in scoops) / len(scoops))
        assert rec["metrics"]["sur"] == pytest.approx(cell["sur"])
        assert rec["fault"] is None and cell["faults"] == 0
    afs = next(c for c in summary["cells"] if c["group"] == "afs")
    assert afs["afs_total"] == pytest.approx(by_group["afs"]["metrics"]["afs"]) and 0.0 < afs["afs_total"] < 1.0
    assert [c["seeds"] for c in summary["conditions"]] == [[by_group[g]["seed"]] for g in ("seen", "unseen", "afs")]
    md = (smoke / "eval.md").read_text()
    assert "| seen | white_circular | cereal | 1 |" in md and "| AFS | white_circular | cereal | 1 x 2 scoops |" in md
    assert (smoke / "eval.png").read_bytes()[:4] == b"\x89PNG"
    assert (smoke / "trajectories.png").read_bytes()[:4] == b"\x89PNG" and summary["files"]["trajectories"]


def test_the_tip_path_is_what_the_robot_did(smoke: Path) -> None:
    """The recorded path, from the measured joints: the expert's spoon goes down into the bowl, stays
    within its inner wall while below the rim, and comes back up."""
    from imrl_ctrl.config import load_bowl
    from imrl_ctrl.sim.bowls import make_bowl

    rec = next(r for r in _lines(smoke) if r["group"] == "seen")
    p = np.asarray(rec["tip_path_mm"])
    assert p.ndim == 2 and p.shape[1] == 3 and len(p) > 30  # 10 Hz over the episode's seconds
    geo = make_bowl(load_bowl(rec["bowl"]))
    rim = 1e3 * geo.rim_height_m
    below = p[:, 2] < rim
    assert below.any() and p[0, 2] > rim and p[-1, 2] > rim, "down into the bowl and back out"
    assert p[below, 2].min() >= 1e3 * geo.inner_bottom_z_m - 1.0, "never through the floor"
    inside = geo.inner_boundary_distance(p[below, :2] / 1e3)
    assert inside.min() > 0.0, "below the rim, the tip stays inside the inner wall"


def test_a_rerun_reuses_every_episode(smoke: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = (smoke / EPISODES_FILE).read_text()
    assert main([*SMOKE, "--workers", "1", "--out", str(smoke)]) == 0
    assert "reusing 3 finished episodes" in capsys.readouterr().out
    assert (smoke / EPISODES_FILE).read_text() == before


def test_the_same_seed_gives_the_same_episode(smoke: Path, tmp_path: Path) -> None:
    out = tmp_path / "seen2"
    assert main([*SMOKE, "--only", "seen", "--episodes", "2", "--workers", "2", "--out", str(out)]) == 0
    recs = sorted(_lines(out), key=lambda r: r["episode"])
    assert [r["episode"] for r in recs] == [0, 1] and recs[0]["seed"] != recs[1]["seed"]
    first = next(r for r in _lines(smoke) if r["group"] == "seen")
    assert _outcome(recs[0]) == _outcome(first)  # another matrix, two workers: the same episode
