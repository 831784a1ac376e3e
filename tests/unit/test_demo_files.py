"""Demonstration files without a simulation: the writer's layout, filter keys and crash safety,
the reader's errors, and the recorder's step logic on synthetic observations."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from imrl_ctrl.config import load_bowl, load_food
from imrl_ctrl.recording import (
    DemoSteps,
    DemoWriter,
    OutputExistsError,
    RecordingError,
    RecordingPolicy,
    env_args,
    scoop_point_of,
)
from imrl_ctrl.sim.bowls import make_bowl
from imrl_ctrl.sim.planning import tip_params
from imrl_ctrl.sim.privileged import SimPrivileged
from imrl_ctrl.types import CameraModel, Frames, JointTarget, Observation, frozen_array
from policies.demos import OBS_KEYS, DemoFile, DemoFormatError

H = W = 16


def _steps(T: int = 5, food: str = "cereal", done: bool = True) -> DemoSteps:
    rng = np.random.default_rng(T)
    mask = np.zeros((T, H, W), dtype=bool)
    mask[:, 4:12, 4:12] = True
    return DemoSteps(
        t=np.arange(T) * 0.1,
        eye_in_hand_rgb=rng.integers(0, 255, (T, H, W, 3), dtype=np.uint8),
        env_rgb=rng.integers(0, 255, (T, H, W, 3), dtype=np.uint8),
        env_depth=rng.uniform(0.3, 0.6, (T, H, W)).astype(np.float16),
        joint_pos=rng.normal(size=(T, 6)),
        tip_pose=rng.normal(size=(T, 5)),
        joint_vel=rng.normal(size=(T, 6)),
        actions=rng.normal(size=(T, 6)),
        tip_targets=rng.normal(size=(T, 5)),
        env_camera_intrinsics=np.eye(3).ravel(),
        env_camera_pose=np.eye(4).ravel(),
        phase=tuple(["approach"] * (T - 1) + ["hold"]),
        eye_in_hand_food_mask=mask,
        env_food_mask=mask.copy(),
        scoop_point=np.full((T, 2), 0.5, dtype=np.float32),
        scoop_point_valid=np.ones(T, dtype=bool),
        fullness=np.full(T, 0.4, dtype=np.float32),
        food=food,
        property="granular",
        bowl="white_circular",
        done=done,
    )


class _Result:
    """The fields of a ScoopResult the writer reads."""

    def __init__(self, success: bool) -> None:
        self.success, self.outcome, self.scooped_count = success, "success" if success else "too_little", 3


def _write(path: Path, n: int, **kw: object) -> DemoWriter:
    w = DemoWriter(path, env_args({"policy": "test"}), **kw)  # type: ignore[arg-type]
    for i in range(n):
        w.add_demo(_steps(3 + i), fill_fraction=0.5, seed=i, result=_Result(i % 2 == 0), policy="test")  # type: ignore[arg-type]
    return w


def test_round_trip_layout_and_filter_keys(tmp_path: Path) -> None:
    path = tmp_path / "d.hdf5"
    w = _write(path, 12)
    assert (w.demos, w.samples) == (12, sum(3 + i for i in range(12)))
    with h5py.File(path, "r") as f:
        assert f["data"].attrs["total"] == w.samples
        assert [n.decode() for n in f["mask/valid"][()]] == ["demo_9"]  # every 10th: N % 10 == 9
        assert len(f["mask/train"]) == 11 and b"demo_9" not in f["mask/train"][()]
        assert [n.decode() for n in f["mask/success"][()]] == [f"demo_{i}" for i in range(0, 12, 2)]
        img = f["data/demo_0/obs/env_rgb"]
        assert img.chunks == (1, H, W, 3) and img.compression == "gzip"
        assert f["data/demo_0/obs/env_food_mask"].dtype == np.bool_
        np.testing.assert_array_equal(f["data/demo_1/rewards"][()], [0, 0, 0, 0])  # not a success
        np.testing.assert_array_equal(f["data/demo_2/rewards"][()], [0, 0, 0, 0, 1])
        np.testing.assert_array_equal(f["data/demo_2/dones"][()], [0, 0, 0, 0, 1])
    with DemoFile(path) as d:
        assert d.demos() == [f"demo_{i}" for i in range(12)]
        assert d.demos("valid") == ["demo_9"]
        assert d.filter_keys() == ["success", "train", "valid"]
        demo = d.demo("demo_3")
        ref = _steps(6)
        for k in OBS_KEYS:
            np.testing.assert_array_equal(demo.obs[k], getattr(ref, k))
        np.testing.assert_array_equal(demo.actions, ref.actions)
        assert demo.phase == ref.phase and demo.num_samples == 6
        assert demo.attrs["seed"] == 3 and demo.attrs["food"] == "cereal" and demo.attrs["success"] is False
        assert d.labels().food == ("cereal",) and d.env_args["env_kwargs"] == {"policy": "test"}
        with pytest.raises(KeyError, match="valid: success, train, valid"):
            d.demos("test")


def test_an_existing_file_is_refused_unless_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "d.hdf5"
    path.write_bytes(b"keep me")
    with pytest.raises(OutputExistsError, match="--overwrite"):
        DemoWriter(path, env_args({}))
    assert path.read_bytes() == b"keep me"
    _write(path, 1, overwrite=True)
    with DemoFile(path) as d:
        assert len(d) == 1


def test_a_killed_recording_keeps_its_finished_demos(tmp_path: Path) -> None:
    """SIGKILL while the next demo is being simulated: the file holds every finished demo."""
    path = tmp_path / "d.hdf5"
    code = textwrap.dedent(
        f"""
        import sys, time
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_demo_files import _write
        _write(__import__("pathlib").Path({str(path)!r}), 2)
        print("written", flush=True)
        time.sleep(60)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "written"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    with DemoFile(path) as d:
        assert d.demos() == ["demo_0", "demo_1"] and d.total == 3 + 4


def test_an_interrupted_demo_leaves_the_file_as_before(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "d.hdf5"
    w = _write(path, 2)
    real = DemoWriter._write_masks
    calls = {"n": 0}

    def interrupted(self: DemoWriter, f: h5py.File, names: list[str], successes: list[str]) -> None:
        calls["n"] += 1
        if calls["n"] == 1:
            raise KeyboardInterrupt
        real(self, f, names, successes)

    monkeypatch.setattr(DemoWriter, "_write_masks", interrupted)
    with pytest.raises(KeyboardInterrupt):
        w.add_demo(_steps(4), fill_fraction=0.5, seed=9, result=None, policy="test")
    with DemoFile(path) as d:
        assert d.demos() == ["demo_0", "demo_1"] and d.total == 7


@pytest.mark.parametrize(
    ("damage", "named"),
    [
        (lambda f: f["data/demo_1/obs"].__delitem__("env_food_mask"), "data/demo_1/obs/env_food_mask"),
        (lambda f: f.__delitem__("mask"), "'mask'"),
        (lambda f: f["data"].attrs.__delitem__("env_args"), "'env_args'"),
        (lambda f: f["data/demo_0"].attrs.__delitem__("food"), "'food'"),
        (lambda f: f["data/demo_0"].__delitem__("actions"), "data/demo_0/actions"),
        (lambda f: f["data"].attrs.__setitem__("total", 1), "total"),
        (lambda f: f["data/demo_0"].__delitem__("tip_targets"), "data/demo_0/tip_targets"),
        (lambda f: f["data"].attrs.__setitem__("layout_version", 1), "layout version 1"),
    ],
)
def test_the_reader_names_what_is_missing(tmp_path: Path, damage, named: str) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "d.hdf5"
    _write(path, 2)
    with h5py.File(path, "a") as f:
        damage(f)
    with pytest.raises(DemoFormatError) as exc:
        DemoFile(path)
    assert named in str(exc.value) and "imrl-record" in str(exc.value)


def test_the_reader_checks_shapes_and_filter_keys(tmp_path: Path) -> None:
    path = tmp_path / "d.hdf5"
    _write(path, 2)
    with h5py.File(path, "a") as f:
        del f["data/demo_1/obs/joint_pos"]
        f["data/demo_1/obs"].create_dataset("joint_pos", data=np.zeros((4, 7)))
    with pytest.raises(DemoFormatError, match=r"joint_pos has shape \(4, 7\), expected \(T, 6\)"):
        DemoFile(path)
    _write(path, 1, overwrite=True)
    with h5py.File(path, "a") as f:
        f["mask"].create_dataset("extra", data=np.array([b"demo_7"]))
    with pytest.raises(DemoFormatError, match="mask/extra names 'demo_7'"):
        DemoFile(path)
    with pytest.raises(FileNotFoundError, match="imrl-record"):
        DemoFile(tmp_path / "none.hdf5")


def test_scoop_point_of_an_empty_mask_is_invalid() -> None:
    x, y, ok = scoop_point_of(np.zeros((H, W), dtype=bool))
    assert np.isnan(x) and np.isnan(y) and not ok
    m = np.zeros((H, W), dtype=bool)
    m[2:14, 2:14] = True
    x, y, ok = scoop_point_of(m)
    assert ok and m[int(y * H), int(x * W)]


class _Counting:
    """A policy that returns targets q = (step, 0, ...), done at step 3; silent at step 1."""

    name = "counting"
    needs_frames = False

    def __init__(self) -> None:
        self.n = 0

    def reset(self, *, seed: int | None = None) -> None:
        self.n = 0

    def act(self, obs: Observation) -> JointTarget | None:
        self.n += 1
        if self.n == 2:
            return None
        return JointTarget(obs.t, frozen_array([self.n, 0, 0, 0, 0, 0]), phase=f"p{self.n}", done=self.n >= 4)


def _obs(t: float, masks: bool = True, frames: bool = True) -> Observation:
    bowl = make_bowl(load_bowl("white_circular"))
    m = np.zeros((H, W), dtype=bool)
    m[3:13, 3:13] = True
    priv = SimPrivileged(
        t=t,
        particles_m=np.array([[0.15, -0.30, 0.01]]),
        radii_m=np.array([0.005]),
        bowl=bowl,
        bowl_origin_m=np.array([0.15, -0.30, 0.0]),
        food=load_food("jello"),
        food_masks={"wrist_cam": m, "env_cam": m} if masks else None,
    )
    img = np.full((1, H, W, 3), 7, dtype=np.uint8)
    cam = CameraModel(K=np.eye(3), T_base_cam=np.eye(4))
    depth = np.full((H, W), 0.5, dtype=np.float32)
    fr = Frames(wrist=img, env=img[0], t=np.array([t]), env_depth=depth, env_camera=cam) if frames else None
    return Observation(t, np.zeros(6), np.zeros(6), np.zeros((1, 6)), frames=fr, privileged=priv)


def test_the_recorder_passes_targets_through_and_stops_at_done() -> None:
    rec = RecordingPolicy(_Counting())
    rec.reset(seed=1)
    out = [rec.act(_obs(0.1 * k)) for k in range(6)]
    assert out[1] is None and all(o is not None for o in out[2:])
    steps = rec.take()
    assert steps is not None and steps.num_samples == 3 and steps.done  # steps 1, 3, 4 (done)
    np.testing.assert_array_equal(steps.actions[:, 0], [1, 3, 4])
    np.testing.assert_allclose(steps.t, [0.0, 0.2, 0.3])
    assert steps.phase == ("p1", "p3", "p4")
    assert (steps.food, steps.property, steps.bowl) == ("jello", "semi_solid", "white_circular")
    assert steps.scoop_point_valid.all() and steps.env_food_mask.shape == (3, H, W)
    assert ((steps.fullness >= 0) & (steps.fullness <= 1)).all()
    assert steps.env_depth.shape == (3, H, W) and steps.env_camera_pose.shape == (16,)
    np.testing.assert_allclose(steps.tip_targets, [tip_params(q) for q in steps.actions])  # the tip at each action
    np.testing.assert_allclose(steps.tip_pose, [tip_params(np.zeros(6))] * 3)
    assert rec.take() is None  # taken


def test_the_recorder_says_what_it_needs() -> None:
    rec = RecordingPolicy(_Counting())
    with pytest.raises(RecordingError, match="masks=True"):
        rec.act(_obs(0.0, masks=False))
    rec.reset()
    with pytest.raises(RecordingError, match="without camera frames"):
        rec.act(_obs(0.0, frames=False))
