"""``imrl-ursim``'s camera frames and its scoring of the food, and a learned policy over RTDE that
sees those frames (each test starts its own emulator on its own loopback address)."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from imrl_ctrl.camera import CameraError
from imrl_ctrl.config import load_bowl, load_food, load_run
from imrl_ctrl.sim.cameras import Cameras, camera_model
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.ursim.client import Ursim, UrsimJudge, loopback_address
from imrl_ctrl.ursim.frames import CAMERA_PORT, HEADER, MAGIC_ERROR, UrsimCamera

pytestmark = pytest.mark.sim
pytest.importorskip("rtde_control")
# torch before any GL context in this process: importing torchvision after one was made and
# closed here crashed the interpreter (the learned policy's test imports it)
pytest.importorskip("torchvision")

HOME = [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]


def test_the_emulators_frames_are_its_scene_rendered_at_its_state() -> None:
    with Ursim(loopback_address(), "--initial-q", *map(str, HOME)) as u:
        cams = {c: UrsimCamera(u.bind, c) for c in ("wrist_cam", "env_cam")}
        frames = {c: cam.grab() for c, cam in cams.items()}
        rgbd_cam = UrsimCamera(u.bind, "env_cam", depth=True)
        rgbd = rgbd_cam.grab()
        rgbd_cam.close()
        with u.control() as ctl:
            q = np.array(ctl.call("state")["q"])
        # an unknown camera: the server says so, and the connection still serves
        with socket.create_connection((u.bind, CAMERA_PORT), timeout=10) as s:
            s.sendall(b"nose_cam\n")
            magic, _, _, _, n = HEADER.unpack(s.recv(HEADER.size, socket.MSG_WAITALL))
            assert magic == MAGIC_ERROR and b"unknown camera 'nose_cam'" in s.recv(n, socket.MSG_WAITALL)
        t1 = cams["wrist_cam"].robot_t
        time.sleep(0.2)
        cams["wrist_cam"].grab()
        t2 = cams["wrist_cam"].robot_t
        for cam in cams.values():
            cam.close()
    assert t2 > t1 >= 0.0, "each frame is stamped with the emulator's time when it was taken"
    rc = load_run()
    world = World(SceneSpec(load_bowl("white_circular"), load_food("none"), rc.fill_fraction, 0, rc.sim))
    world.robot.teleport(world.data, q)
    mujoco.mj_forward(world.model, world.data)
    local = Cameras(world.model, rc.sim.render_size_px)
    for c, frame in frames.items():
        assert frame.rgb.shape == (rc.sim.render_size_px, rc.sim.render_size_px, 3)
        mine = local.render(world.data, c).astype(np.int16)
        assert np.abs(frame.rgb.astype(np.int16) - mine).mean() < 1.0, c  # the same scene, the same pose
        assert frame.rgb.std() > 5.0, "an image, not a blank frame"
        assert frame.depth is None and frame.camera is None, "a colour camera unless RGB-D was asked for"
    # the RGB-D environment camera: the same colour, the scene's depth, and the camera's calibration
    assert rgbd.depth is not None and rgbd.camera is not None
    assert np.abs(rgbd.rgb.astype(np.int16) - frames["env_cam"].rgb.astype(np.int16)).mean() < 1.0
    np.testing.assert_allclose(rgbd.depth, local.render_depth(world.data, "env_cam"), atol=1e-4)
    mine_cam = camera_model(world.model, world.data, "env_cam", rc.sim.render_size_px)
    np.testing.assert_allclose(rgbd.camera.K, mine_cam.K)
    np.testing.assert_allclose(rgbd.camera.T_base_cam, mine_cam.T_base_cam, atol=1e-9)
    local.close()


def test_no_emulator_no_frames_is_a_clear_error() -> None:
    with pytest.raises(CameraError, match=r"no camera frames at .*imrl-ursim serves them"):
        UrsimCamera(loopback_address(), "wrist_cam", first_timeout_s=1.0)
    with pytest.raises(CameraError, match="unknown camera"):
        UrsimCamera("127.0.0.1", "nose_cam")


def test_the_emulator_scores_each_scoop_on_its_own_food() -> None:
    with Ursim(loopback_address(), "--food", "cereal", "--fill", "0.3") as u:
        judge = UrsimJudge(u.bind)
        judge.begin()
        res = judge.end(0, completed=True, policy_phase="test")
        judge.close()
        with u.control() as ctl:
            left = ctl.call("state")["particles_active"]
    # the spoon never went into the bowl: nothing in it, nothing eaten, nothing spilled
    assert res.outcome == "too_little" and res.scooped_count == 0 and res.spilled_count == 0
    assert res.policy_phase == "test" and res.duration_s >= 0.0
    assert left > 0
    with Ursim(loopback_address()) as u, pytest.raises(RuntimeError, match="--food"):
        UrsimJudge(u.bind)


def test_a_learned_policy_over_rtde_acts_on_the_emulators_frames(tmp_path: Path) -> None:
    """The arm-only emulator keeps real time here (with food it does not on 2 cores: the SUR
    comparison over RTDE is a benchmark, imrl-bench-rtde --policy-sur)."""
    from imrl_ctrl.cli.run import main as run_main

    with Ursim(loopback_address()) as u:
        args = ["--backend", "ur", "--host", u.bind, "--camera", "ursim", "--scoops", "1"]
        rc = run_main([*args, "--out", str(tmp_path)])
        with u.control() as ctl:
            served = ctl.call("state")["frames_served"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert rc == 0 and summary["executor_state"] == "STOPPED", summary["fault"]
    assert summary["scoops_run"] == 1 and summary["scoops"] == [], "no food, no judge: nothing scored"
    ages = summary["frame_age_ms"]
    assert ages["wrist"]["n"] >= 10 and ages["env"]["n"] == ages["wrist"]["n"], "the policy saw the frames"
    assert ages["wrist"]["p50"] < 300.0
    assert served >= 2 * ages["wrist"]["n"]
