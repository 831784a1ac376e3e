"""The BC stage end to end: imrl-train --smoke (representation then BC on its own renders), the
smoke policy scooping through the executor and the safety layer, and policies that output garbage
being stopped by the safety layer (the same garbage without it hits the bowl)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from imrl_ctrl.cli.run import main as run_main
from imrl_ctrl.cli.train import main as train_main
from imrl_ctrl.config import load_bowl, load_food, load_robot, load_run
from imrl_ctrl.episode import home_q, run_scoops
from imrl_ctrl.policy_factory import make_policy
from imrl_ctrl.sim.planning import heading, tip_pose
from imrl_ctrl.sim.robot import T_TOOL0_TIP, ik_closest
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.telemetry import Telemetry
from policies.bc import policy_model_from
from policies.bc_train import save_policy
from policies.config import BCTrainConfig, RepresentationTrainConfig
from policies.train import build_model

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def smoke_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """imrl-train --smoke: renders food images and 3 demos, trains both stages briefly."""
    out = tmp_path_factory.mktemp("bc") / "run"
    assert train_main(["--smoke", "--out", str(out), "--export", str(out / "exported")]) == 0
    return out


def test_smoke_training_writes_both_stages_and_a_deployable_policy(smoke_policy: Path) -> None:
    assert (smoke_policy / "representation" / "checkpoints" / "last" / "model.safetensors").is_file()
    policy = smoke_policy / "bc" / "policy"
    doc = json.loads((policy / "checkpoint.json").read_text())
    assert doc["config"]["kind"] == "imrl-bc-policy"
    assert doc["config"]["max_steps"] > 10 and len(doc["config"]["default_scoop_xy"]) == 2
    final = doc["meta"]["final"]
    assert np.isfinite(final["train_nll"]) and 0.0 <= final["train_progress_mae"] <= 1.0
    fallback = np.asarray(doc["config"]["fallback_scoop_m"])  # the shipped config's bc.model.fallback_scoop
    assert doc["config"]["bc"]["model"]["fallback_scoop"] and fallback.ndim == 2 and fallback.shape[1] == 5
    assert len(fallback) >= 2 and np.isfinite(fallback).all()
    rows = (smoke_policy / "bc" / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("epoch,nll,progress_bce") and len(rows) == 1 + 3  # eval_every 1, 3 epochs
    times = json.loads((smoke_policy / "train_times.json").read_text())
    assert times["total_s"] >= times["representation_s"] + times["bc_s"] - 1.0
    exported = smoke_policy / "exported"
    assert (exported / "model.safetensors").read_bytes() == (policy / "model.safetensors").read_bytes()
    assert train_main(["--smoke", "--out", str(smoke_policy), "--resume", "--export", str(exported)]) == 2  # exists


def test_bc_stage_alone_trains_on_an_existing_representation(smoke_policy: Path, tmp_path: Path) -> None:
    rep = smoke_policy / "representation" / "checkpoints" / "last"
    demos = smoke_policy / "smoke_data" / "demos.hdf5"
    argv = ["--stage", "bc", "--out", str(tmp_path / "bc"), "--set", f"bc.representation_checkpoint={rep}",
            "--set", f"bc.data.demos={demos}", "--set", "bc.data.success_only=false", "--set", "bc.optim.epochs=2",
            "--set", "bc.model.action=delta", "--set", "bc.model.absolute_inputs=true",
            "--set", "bc.model.anchor_heading=false", "--set", "bc.model.thin_food_submersion_m=null",
            "--set", "bc.model.fallback_scoop=false", "--set", "bc.model.fallback_stall_steps=null",
            "--set", "bc.storage=fp32"]
    assert train_main(argv) == 0
    doc = json.loads((tmp_path / "bc" / "policy" / "checkpoint.json").read_text())
    assert doc["config"]["bc"]["model"]["action"] == "delta" and doc["meta"]["representation"] == str(rep)
    assert train_main(argv) == 2  # a trained policy is never overwritten


def test_bc_with_augmented_copies_trains_on_them(
    smoke_policy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """bc.data.augment_copies: the trunk encodes that many augmented copies of every training frame
    and each sample draws from them, so the same seed trains other weights than without copies."""
    rep = smoke_policy / "representation" / "checkpoints" / "last"
    demos = smoke_policy / "smoke_data" / "demos.hdf5"
    base = ["--stage", "bc", "--set", f"bc.representation_checkpoint={rep}", "--set", f"bc.data.demos={demos}",
            "--set", "bc.data.success_only=false", "--set", "bc.optim.epochs=2", "--set", "bc.storage=fp32"]
    weights = []
    for copies in (0, 2):
        out = tmp_path / f"bc{copies}"
        assert train_main([*base, "--out", str(out), "--set", f"bc.data.augment_copies={copies}"]) == 0
        log = capsys.readouterr().out
        assert ("2 augmented copies of every training frame" in log) == (copies == 2)
        doc = json.loads((out / "policy" / "checkpoint.json").read_text())
        assert doc["config"]["bc"]["data"]["augment_copies"] == copies
        weights.append((out / "policy" / "model.safetensors").read_bytes())
    assert weights[0] != weights[1]


def test_smoke_policy_scoops_end_to_end_through_the_executor(
    smoke_policy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    rc = run_main(["--policy", str(smoke_policy / "bc" / "policy"), "--scoops", "1", "--seed", "2", "--no-images",
                   "--out", str(out)])
    assert rc == 0
    assert "IMRL BC policy" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["executor_state"] == "STOPPED" and summary["fault"] is None
    (scoop,) = summary["scoops"]
    assert scoop["completed"], scoop  # the policy said done (progress or its step limit) before the timeout
    assert summary["loop"]["policy_act_ms"]["p50"] > 0
    tel = np.load(out / "telemetry.npz")
    q = tel["q_measured"]
    assert np.abs(q - q[0]).max() > 0.05  # the arm moved: the policy's targets reached the robot


def test_the_vis_baseline_replays_the_demos_scoop_at_the_anchor_it_measures(
    smoke_policy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """imrl-train --stage vis fits the primitive on the demos; one demo's primitive is that demo's
    own tip targets in its anchor's frame. Closed loop, the simulated spoon dives to the
    primitive's depth under the food's surface at the anchor the run measured, and the scoop ends
    after the primitive's steps."""
    from policies.demos import DemoFile
    from policies.primitive import Primitive, anchor_ref, fit_primitive
    from policies.scene_anchor import scoop_anchor
    from policies.segmentation import ClassicalSegmenter

    demos = smoke_policy / "smoke_data" / "demos.hdf5"
    out = tmp_path / "vis"
    assert train_main(["--stage", "vis", "--out", str(out), "--set", f"bc.data.demos={demos}",
                       "--set", "bc.data.success_only=false"]) == 0
    prim = Primitive.load(out / "policy")
    with DemoFile(demos) as f:
        names = f.demos("train")
        d = f.demo(names[0], obs_keys=["env_rgb", "env_depth"])
        K = np.asarray(d.attrs["env_camera_intrinsics"], dtype=np.float64).reshape(3, 3)
        T = np.asarray(d.attrs["env_camera_pose"], dtype=np.float64).reshape(4, 4)
        anchor = scoop_anchor(d.obs["env_rgb"][0], d.obs["env_depth"][0].astype(np.float32), K, T,
                              ClassicalSegmenter())
        targets = np.asarray(d.tip_targets, dtype=np.float64)
    assert anchor is not None and set(prim.demos) <= set(names) and prim.offsets.shape[0] > 10
    one = fit_primitive(demos, names[:1])
    ref, _ = anchor_ref(anchor, "surface", True)
    assert one.offsets.shape == targets.shape
    np.testing.assert_allclose(one.offsets[:, 2], targets[:, 2] - ref[2], atol=1e-9)  # heights over the surface
    np.testing.assert_allclose(np.hypot(one.offsets[:, 0], one.offsets[:, 1]),
                               np.linalg.norm(targets[:, :2] - ref[:2], axis=1), atol=1e-9)

    run = tmp_path / "run"
    assert run_main(["--policy", str(out / "policy"), "--scoops", "1", "--seed", "2", "--no-images",
                     "--out", str(run)]) == 0
    assert "Vis baseline" in capsys.readouterr().out
    summary = json.loads((run / "summary.json").read_text())
    (scoop,) = summary["scoops"]
    assert scoop["completed"] and summary["fault"] is None, scoop
    plan = next(json.loads(ln) for ln in (run / "events.jsonl").read_text().splitlines()
                if json.loads(ln).get("kind") == "scoop")["plan"]
    assert plan["progress"] == 1.0  # the primitive ran to its last step
    from imrl_ctrl.sim.planning import tip_params

    lowest = min(tip_params(q)[2] for q in np.load(run / "telemetry.npz")["q_measured"])
    planned = plan["anchor_m"][2] + float(prim.offsets[:, 2].min())
    assert lowest < plan["anchor_m"][2] - 0.003  # into the food, not over it
    assert lowest == pytest.approx(planned, abs=0.008)


# --- garbage policies -------------------------------------------------------------------------------

REP = RepresentationTrainConfig.model_validate({"encoder": {"kind": "small_cnn", "input_size_px": 32}})


def _garbage_policy(folder: Path, target: np.ndarray) -> Path:
    """A policy whose every action is ``target`` (its mixture's best mode is pinned there)."""
    bc = BCTrainConfig()
    torch.manual_seed(0)
    m = policy_model_from(build_model(REP, 3), bc.model, REP.encoder.input_size_px)
    modes = bc.model.modes
    with torch.no_grad():
        m.bc.gmm.out.weight.zero_()
        bias = m.bc.gmm.out.bias
        bias.zero_()
        bias[0] = 5.0  # mode 0 is the most likely
        bias[modes : modes + 6] = torch.as_tensor(target, dtype=torch.float32)  # its mean; act_mean 0, act_std 1
        m.bc.progress.weight.zero_()
        m.bc.progress.bias.fill_(-8.0)  # never done: the scoop runs to its step limit
    save_policy(folder, m, REP, bc.model_copy(update={"storage": "fp32"}), ["a"], 40, [0.5, 0.5], {}, {})
    return folder


def _dive_target() -> np.ndarray:
    """Joint positions that put the spoon tip 3 cm below the bowl's floor at its centre."""
    cfg = load_run("default", {"policy": "expert"})
    world = World(SceneSpec(load_bowl(cfg.bowl), load_food("cereal"), 0.3, 0, cfg.sim))
    robot = load_robot(cfg.robot)
    o = world.bowl_origin_m
    u = heading(np.arctan2(o[1], o[0]) + np.pi / 4)
    return ik_closest(tip_pose(o - np.array([0.0, 0.0, 0.03]), u, np.deg2rad(20.0)), T_TOOL0_TIP, home_q(world, robot))


def _run_garbage(policy_dir: Path, safety: str) -> tuple[dict, dict, np.ndarray]:
    cfg = load_run("default", {"policy": str(policy_dir), "scoops": 1, "safety": safety, "fill_fraction": 0.3})
    policy, _ = make_policy(cfg.policy, cfg.executor.policy_hz, cfg.seed)
    tel = Telemetry()
    res = run_scoops(cfg, load_bowl(cfg.bowl), load_food(cfg.food), load_robot(cfg.robot), policy, tel, frames=False)
    scoop = res.scoops[0].as_dict() if res.scoops else {}
    return scoop, res.loop, tel.column("q_measured")


def test_a_policy_diving_into_the_bowl_is_stopped_by_the_layer_not_by_luck(tmp_path: Path) -> None:
    policy = _garbage_policy(tmp_path / "dive", _dive_target())
    off, _, _ = _run_garbage(policy, "off")
    assert off["collision"], off  # without the layer the same targets drive the spoon into the bowl
    on, loop, _ = _run_garbage(policy, "default")
    assert not on["collision"] and not on["arm_contact"], on
    assert on["max_spoon_bowl_force_n"] < 15.0
    assert loop["interventions"].get("certify", 0) > 0  # the certification braked it


def test_a_policy_outputting_nan_is_stopped_and_the_robot_stays_put(tmp_path: Path) -> None:
    policy = _garbage_policy(tmp_path / "nan", np.full(6, np.nan))
    scoop, loop, q = _run_garbage(policy, "default")
    assert loop["interventions"].get("validate", 0) > 0
    assert loop["watchdog"].get("silence_holds", 0) > 0, loop  # no valid target: the watchdog braked and held
    assert np.abs(q - q[0]).max() < 1e-3
    assert not scoop.get("collision", False)
