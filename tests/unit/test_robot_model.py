"""The UR3e MJCF against UR's published kinematics and the issue's naming contract."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from ur_analytic_ik import ur3e

from imrl_ctrl.sim.robot import (
    SPOON_DISH_HALF_WIDTH_M,
    SPOON_DISH_MAX_M,
    SPOON_DISH_MIN_M,
    SPOON_VOLUME_M3,
    T_TOOL0_TIP,
    IKError,
    RobotModel,
    fk_tool0,
    ik_closest,
)
from imrl_ctrl.sim.scene import ASSET_DIR
from imrl_ctrl.types import JOINT_NAMES


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ASSET_DIR / "ur3e.xml"))


def test_joint_names_and_order(model: mujoco.MjModel) -> None:
    assert tuple(model.joint(i).name for i in range(model.njnt)) == JOINT_NAMES


def test_tool0_matches_independent_ur3e_fk_on_500_configs(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    site = model.site("tool0").id
    rng = np.random.default_rng(1)
    worst_pos, worst_rot = 0.0, 0.0
    for _ in range(500):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 6)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        T = np.asarray(ur3e.forward_kinematics(*q))
        worst_pos = max(worst_pos, float(np.linalg.norm(data.site_xpos[site] - T[:3, 3])))
        worst_rot = max(worst_rot, float(np.abs(data.site_xmat[site].reshape(3, 3) - T[:3, :3]).max()))
    assert worst_pos < 1e-12  # what the README claims (measured 3.7e-16 m); the first issue asked 1e-4
    assert worst_rot < 1e-6


def test_zero_configuration_is_the_controllers(model: mujoco.MjModel) -> None:
    # UR3e at q = 0: flange at (a2 + a3, -(d4 + d6), d1 - d5) in the base frame
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    expected = [-0.24355 - 0.2132, -(0.13105 + 0.0921), 0.15185 - 0.08535]
    np.testing.assert_allclose(data.site_xpos[model.site("tool0").id], expected, atol=1e-9)


def test_spoon_tip_transform_matches_the_model(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    rng = np.random.default_rng(2)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 6)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        T = fk_tool0(q) @ T_TOOL0_TIP
        np.testing.assert_allclose(T[:3, 3], data.site_xpos[model.site("spoon_tip").id], atol=1e-9)
        np.testing.assert_allclose(T[:3, :3], data.site_xmat[model.site("spoon_tip").id].reshape(3, 3), atol=1e-9)


def test_required_sites_cameras_and_spoon_volume(model: mujoco.MjModel) -> None:
    for site in ("tool0", "spoon_tip"):
        assert model.site(site).id >= 0
    assert model.camera("wrist_cam").id >= 0
    # a tablespoon's dish: the paper's 18 % of a 0.74 qt bowl in 10 scoops is 12.6 ml a scoop
    assert 12.6e-6 < SPOON_VOLUME_M3 < 16e-6
    # the dish's inside as the metrics read it (SPOON_DISH_MIN_M/MAX_M) is the MJCF's: floor top,
    # wall tops, the side walls' inner faces, the back wall's front face (the dish frame's origin)
    def box(name: str) -> tuple[np.ndarray, np.ndarray]:
        g = model.geom(name)
        return np.asarray(g.pos) - np.asarray(g.size), np.asarray(g.pos) + np.asarray(g.size)

    floor_top = box("spoon_bottom")[1][0]
    np.testing.assert_allclose(
        [floor_top, box("spoon_left")[1][0], box("spoon_right")[1][0], box("spoon_back")[1][0]],
        [SPOON_DISH_MIN_M[0], SPOON_DISH_MAX_M[0], SPOON_DISH_MAX_M[0], SPOON_DISH_MAX_M[0]],
        atol=1e-9,
    )
    np.testing.assert_allclose(
        [box("spoon_right")[1][1], box("spoon_left")[0][1], box("spoon_back")[1][2], box("spoon_lip")[0][2]],
        [SPOON_DISH_MIN_M[1], SPOON_DISH_MAX_M[1], SPOON_DISH_MIN_M[2], SPOON_DISH_MAX_M[2]],
        atol=1e-9,
    )
    np.testing.assert_allclose(np.prod(SPOON_DISH_MAX_M - SPOON_DISH_MIN_M), SPOON_VOLUME_M3, rtol=1e-9)
    assert box("spoon_bottom")[1][1] == pytest.approx(SPOON_DISH_HALF_WIDTH_M, abs=1e-9)
    assert box("spoon_left")[1][1] == pytest.approx(SPOON_DISH_HALF_WIDTH_M, abs=1e-9)
    # policies/ cannot import imrl_ctrl: its copies of the dish's sizes must agree with the MJCF's
    from imrl_ctrl.sim.expert import DISH_HALF_WIDTH_M as EXPERT_HALF_WIDTH_M
    from policies.scene_anchor import DISH_HALF_WIDTH_M

    assert DISH_HALF_WIDTH_M == pytest.approx(EXPERT_HALF_WIDTH_M) == pytest.approx(SPOON_DISH_HALF_WIDTH_M + 0.002)
    # link masses from UR's published UR3e figures
    masses = [
        model.body(n).mass[0]
        for n in ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")
    ]
    np.testing.assert_allclose(masses, [1.98, 3.4445, 1.437, 0.871, 0.805, 0.261])


def test_ik_roundtrip_and_branch_guard() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 6)
        T = fk_tool0(q) @ T_TOOL0_TIP
        q2 = ik_closest(T, T_TOOL0_TIP, q + rng.normal(0, 0.01, 6))
        np.testing.assert_allclose(fk_tool0(q2) @ T_TOOL0_TIP, T, atol=1e-7)
        assert np.max(np.abs(q2 - q)) < 0.1
    far = np.eye(4)
    far[:3, 3] = [2.0, 0.0, 0.0]
    with pytest.raises(IKError, match="no IK solution"):
        ik_closest(far, T_TOOL0_TIP, np.zeros(6))
    q = np.array([0.7, -1.2, 1.7, 1.5, 0.9, -0.6])
    T = fk_tool0(q) @ T_TOOL0_TIP
    with pytest.raises(IKError, match="another arm branch"):
        ik_closest(T, T_TOOL0_TIP, q + np.array([0, 0, 1.0, 0, 0, 0]), max_step_rad=0.2)


def test_servo_tracks_a_step_and_holds_against_gravity(model: mujoco.MjModel) -> None:
    spec = mujoco.MjSpec.from_file(str(ASSET_DIR / "ur3e.xml"))
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    m = spec.compile()
    d = mujoco.MjData(m)
    robot = RobotModel(m)
    q0 = np.array([0.7, -1.2, 1.7, 1.5, 0.9, -0.6])
    robot.teleport(d, q0)
    for _ in range(500):  # 1 s holding: gravity is compensated, the pose must not sag
        mujoco.mj_step(m, d)
    assert np.max(np.abs(robot.q(d) - q0)) < 1e-3
    q1 = q0 + np.array([0.05, -0.05, 0.05, 0.1, -0.1, 0.1])
    robot.set_servo(d, q1, np.zeros(6))
    for _ in range(500):
        mujoco.mj_step(m, d)
    assert np.max(np.abs(robot.q(d) - q1)) < 2e-3  # a stiff position servo, like servoJ
