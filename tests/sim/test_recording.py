"""A real recording through the executor and the expert: one short cereal demo at 64 px with
imrl-record, and one water scoop with imrl-run --record; the file is checked with h5py alone."""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from imrl_ctrl.cli import record as record_cli
from imrl_ctrl.cli.run import main as run_main
from imrl_ctrl.config import SimConfig, load_bowl, load_food
from imrl_ctrl.sim.labels import fullness_of, scene_labels
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.types import JointTarget, Observation, Policy
from policies.demos import DemoFile

pytestmark = pytest.mark.sim
SIZE = 64


class _Spy:
    """The expert, with a log of every target it returned."""

    def __init__(self, inner: Policy) -> None:
        self.inner, self.name, self.needs_frames = inner, inner.name, inner.needs_frames
        self.log: list[JointTarget] = []

    def reset(self, *, seed: int | None = None) -> None:
        self.inner.reset(seed=seed)

    def act(self, obs: Observation) -> JointTarget | None:
        target = self.inner.act(obs)
        if target is not None:
            self.log.append(target)
        return target


@dataclass
class Recorded:
    rc: int
    path: Path
    spies: list[_Spy]
    stdout: str


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    tmp = tmp_path_factory.mktemp("rec")
    cfg = tmp / "one.yaml"
    cfg.write_text(f"foods: [cereal]\ndemos_per_food: 1\nrender_size_px: {SIZE}\nfill_range: [0.4, 0.4]\n")
    out = tmp / "demos.hdf5"
    spies: list[_Spy] = []
    real = record_cli.make_policy

    def spying(spec: str, policy_hz: float, seed: int, **kw: Any) -> tuple[Any, str]:
        policy, desc = real(spec, policy_hz, seed, **kw)
        spies.append(_Spy(policy))
        return spies[-1], desc

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(record_cli, "make_policy", spying)
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = record_cli.main(["--config", str(cfg), "--out", str(out)])
    return Recorded(rc, out, spies[1:], buf.getvalue())  # spies[0]: the policy check before the run


def test_the_layout_is_robomimics(recorded: Recorded) -> None:
    assert recorded.rc == 0
    with h5py.File(recorded.path, "r") as f:
        data = f["data"]
        assert list(data) == ["demo_0"]
        env = json.loads(data.attrs["env_args"])
        assert set(env) == {"env_name", "type", "env_kwargs"}
        kw = env["env_kwargs"]
        assert kw["render_size_px"] == SIZE == kw["run"]["sim"]["render_size_px"]
        assert kw["bowl"]["name"] == "white_circular" and kw["record"]["demos_per_food"] == 1
        assert kw["foods"]["cereal"]["property"] == "granular" and kw["run"]["scoops"] == 1
        assert data.attrs["date"] and data.attrs["repository_version"].startswith("imrl ")
        g = data["demo_0"]
        T = int(g.attrs["num_samples"])
        assert data.attrs["total"] == T > 30
        assert g.attrs["food"] == "cereal" and g.attrs["property"] == "granular" and g.attrs["bowl"] == "white_circular"
        assert g.attrs["fill_fraction"] == 0.4 and g.attrs["seed"] == 0
        obs = g["obs"]
        expect = {
            "eye_in_hand_rgb": ((T, SIZE, SIZE, 3), np.uint8),
            "env_rgb": ((T, SIZE, SIZE, 3), np.uint8),
            "joint_pos": ((T, 6), np.float64),
            "joint_vel": ((T, 6), np.float64),
            "eye_in_hand_food_mask": ((T, SIZE, SIZE), np.bool_),
            "env_food_mask": ((T, SIZE, SIZE), np.bool_),
            "scoop_point": ((T, 2), np.float32),
            "scoop_point_valid": ((T,), np.bool_),
            "fullness": ((T,), np.float32),
            "t": ((T,), np.float64),
        }
        for key, (shape, dtype) in expect.items():
            assert obs[key].shape == shape and obs[key].dtype == dtype, key
        assert obs["env_rgb"].chunks == (1, SIZE, SIZE, 3) and obs["env_rgb"].compression == "gzip"
        assert g["actions"].shape == (T, 6) and g["actions"].dtype == np.float64
        assert np.all(np.diff(obs["t"][()]) > 0)
        assert "cereal" in recorded.stdout and "samples" in recorded.stdout


def test_actions_are_what_the_expert_commanded(recorded: Recorded) -> None:
    (spy,) = recorded.spies
    with DemoFile(recorded.path) as f:
        demo = f.demo("demo_0")
    T = demo.num_samples
    first_done = next(k for k, t in enumerate(spy.log) if t.done)
    assert first_done + 1 == T  # up to and including the target that says done
    np.testing.assert_array_equal(demo.actions, np.stack([t.q for t in spy.log[:T]]))
    np.testing.assert_array_equal(demo.obs["t"], [t.t_obs for t in spy.log[:T]])
    assert demo.phase == tuple(t.phase for t in spy.log[:T])
    assert {"approach", "drag", "lift"} <= set(demo.phase)
    # the joints moved toward what was commanded: the last measured pose is near the last target
    assert np.abs(demo.obs["joint_pos"][-1] - demo.actions[-1]).max() < 0.05


def test_masks_are_the_food(recorded: Recorded) -> None:
    with DemoFile(recorded.path) as f:
        demo = f.demo("demo_0")
    env_m, wrist_m = demo.obs["env_food_mask"], demo.obs["eye_in_hand_food_mask"]
    assert env_m.sum(axis=(1, 2)).min() > 20  # the env camera always sees the bowl's food
    drag = np.array([p == "drag" for p in demo.phase])
    assert wrist_m[drag].sum(axis=(1, 2)).min() > 50  # the wrist camera looks into the food while dragging
    food = np.array(load_food("cereal").color_rgba[:3])
    bowl = np.array(load_bowl("white_circular").color_rgba[:3])
    for rgb, m in ((demo.obs["env_rgb"], env_m), (demo.obs["eye_in_hand_rgb"], wrist_m)):
        under = rgb[m].mean(axis=0) / 255.0
        assert np.abs(under - food).max() < 0.08, under
        assert np.linalg.norm(under - food) < 0.3 * np.linalg.norm(under - bowl)


def test_scoop_points_lie_inside_the_mask(recorded: Recorded) -> None:
    with DemoFile(recorded.path) as f:
        demo = f.demo("demo_0")
    m, sp, ok = demo.obs["env_food_mask"], demo.obs["scoop_point"], demo.obs["scoop_point_valid"]
    np.testing.assert_array_equal(ok, m.any(axis=(1, 2)))
    assert ok.all() and np.isfinite(sp).all() and ((sp > 0) & (sp < 1)).all()
    rows, cols = (sp[:, 1] * SIZE).astype(int), (sp[:, 0] * SIZE).astype(int)
    assert m[np.arange(len(m)), rows, cols].all()
    full = demo.obs["fullness"]
    assert ((full > 0.1) & (full < 0.6)).all()


def test_rewards_dones_and_filter_keys(recorded: Recorded) -> None:
    with h5py.File(recorded.path, "r") as f:
        g = f["data/demo_0"]
        success = bool(g.attrs["success"])
        assert success == (g.attrs["outcome"] == "success")  # the flag and the scoop table agree
        rewards, dones = g["rewards"][()], g["dones"][()]
        assert dones[-1] == 1 and dones[:-1].sum() == 0
        assert rewards[-1] == float(success) and rewards[:-1].sum() == 0
        assert list(f["mask/train"][()]) == [b"demo_0"] and len(f["mask/valid"]) == 0
        assert list(f["mask/success"][()]) == ([b"demo_0"] if success else [])
    with DemoFile(recorded.path) as d:
        assert d.labels().food == ("cereal",) and d.demos("train") == ["demo_0"]


def test_recording_again_is_refused(recorded: Recorded, capsys: pytest.CaptureFixture[str]) -> None:
    before = recorded.path.read_bytes()
    assert record_cli.main(["--out", str(recorded.path), "--smoke"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert recorded.path.read_bytes() == before


def test_fullness_label_grows_with_the_fill_and_falls_when_food_is_taken_out() -> None:
    """The scene's fullness label against what it must mean, not against the function it calls: a
    fuller bowl reads fuller, and taking the top half of the food out lowers it."""
    labels = []
    for fill in (0.2, 0.6):
        w = World(SceneSpec(load_bowl("white_circular"), load_food("cereal"), fill, 0, SimConfig()))
        w.settle(0.2)
        labels.append(scene_labels(w).fullness)
    assert 0.0 < labels[0] < labels[1] < 1.0, labels
    z = w.particle_positions()[:, 2]
    w.remove_particles(z > np.median(z))
    after = scene_labels(w).fullness
    assert after < labels[1] - 0.05, (labels, after)
    a = w.active  # what a SimPrivileged holds gives the same number as the World
    assert fullness_of(w.particle_positions()[a], w.particles.radii_m[a], w.bowl, w.bowl_origin_m) == after


def test_imrl_run_records_its_scoops(tmp_path: Path) -> None:
    run_cfg = tmp_path / "run.yaml"
    run_cfg.write_text("sim:\n  render_size_px: 32\n")
    out = tmp_path / "run.hdf5"
    argv = ["--config", str(run_cfg), "--policy", "expert", "--food", "water", "--fill", "0.2", "--scoops", "1",
            "--no-images"]
    rc = run_main([*argv, "--out", str(tmp_path / "o"), "--record", str(out)])
    assert rc == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    with DemoFile(out) as f:
        assert f.demos() == ["demo_0"] and summary["record"]["demos"] == 1
        a = f.demo_attrs("demo_0")
        assert (a["food"], a["property"], a["scoop_index"]) == ("water", "liquid", 0)
        assert a["outcome"] == summary["scoops"][0]["outcome"]
        assert f.demo("demo_0", ["env_rgb"]).obs["env_rgb"].shape[1:] == (32, 32, 3)


def test_sequential_scoops_from_one_bowl_are_each_a_demo_starting_from_home(tmp_path: Path) -> None:
    """scoops_per_bowl 2: two demos from the same bowl, seed and fill (the bowl's before its first
    scoop), scoop_index 0 and 1; the second starts from home too, from a bowl with less food."""
    cfg = tmp_path / "two.yaml"
    cfg.write_text(f"foods: [cereal]\ndemos_per_food: 1\nscoops_per_bowl: 2\nrender_size_px: {SIZE}\n"
                   "fill_range: [0.4, 0.4]\n")
    out = tmp_path / "demos.hdf5"
    with contextlib.redirect_stdout(io.StringIO()):
        assert record_cli.main(["--config", str(cfg), "--out", str(out)]) == 0
    with h5py.File(out, "r") as f:
        a, b = f["data/demo_0"], f["data/demo_1"]
        assert (a.attrs["scoop_index"], b.attrs["scoop_index"]) == (0, 1)
        assert a.attrs["seed"] == b.attrs["seed"] and a.attrs["fill_fraction"] == b.attrs["fill_fraction"]
        np.testing.assert_allclose(b["obs/joint_pos"][0], a["obs/joint_pos"][0], atol=0.02)  # both from home
        if a.attrs["scooped_count"] > 0:
            assert b["obs/fullness"][0] < a["obs/fullness"][0]
        assert f["data"].attrs["total"] == a.attrs["num_samples"] + b.attrs["num_samples"]
