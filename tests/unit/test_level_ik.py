"""Level-spoon projection (safety/level_ik.py): mink differential IK keeps the dish within tilt_max."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

from imrl_ctrl.config import load_robot
from imrl_ctrl.sim.planning import heading, tip_pose
from imrl_ctrl.sim.robot import T_TOOL0_TIP, ik_closest
from safety.level_ik import LevelSpoonIK, Projection
from safety.limits import JointLimits

ROOT = Path(__file__).resolve().parents[2]
TILT_MAX_RAD = float(np.deg2rad(15.0))
BOWL_XY_M = (0.15, -0.30)
CARRY_Z_M = 0.15  # tip height over the bowl while carrying (rim ~0.062 m)
#: measured: daqp and osqp (eps 1e-9) projections differ by < 1e-8 rad per joint
SOLVERS_AGREE_RAD = 1e-6

# (pitch [deg] (+ = tip down), heading [deg]) carry targets that are reachable and whose level fix
# stays on the branch within 1 rad per joint
TILTED = [(p, y) for p in (20, 30, 45) for y in (-120, -90, -60, 0)] + [
    (p, y) for p in (-20, -30) for y in (-120, -90, 0)
] + [(-45, 0)]  # fmt: skip


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ROOT / "imrl_ctrl/assets/ur3e.xml"))


@pytest.fixture(scope="module")
def limits() -> JointLimits:
    return JointLimits.ur3e()


@pytest.fixture(scope="module")
def solvers(model: mujoco.MjModel, limits: JointLimits) -> dict[str, LevelSpoonIK]:
    return {s: LevelSpoonIK(model, limits, TILT_MAX_RAD, solver=s) for s in ("daqp", "osqp")}


def carry_target(pitch_deg: float, yaw_deg: float, z_m: float = CARRY_Z_M) -> np.ndarray:
    """Joint target (6,) putting the tip over the bowl, dish heading yaw_deg, pitched down pitch_deg."""
    T = tip_pose(np.array([*BOWL_XY_M, z_m]), heading(np.deg2rad(yaw_deg)), np.deg2rad(pitch_deg))
    return ik_closest(T, T_TOOL0_TIP, np.asarray(load_robot().home_seed_q_rad))


def tip_position(model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    d = mujoco.MjData(model)
    d.qpos[:6] = q
    mujoco.mj_kinematics(model, d)
    return d.site("spoon_tip").xpos.copy()


@pytest.mark.parametrize("pitch_deg", [-45.0, -20.0, 0.0, 10.0, 30.0])
def test_tilt_convention_matches_tip_pose_pitch(solvers: dict[str, LevelSpoonIK], pitch_deg: float) -> None:
    q = carry_target(pitch_deg, -90.0)
    assert solvers["daqp"].tilt_rad(q) == pytest.approx(abs(np.deg2rad(pitch_deg)), abs=1e-6)


def test_target_within_bound_is_returned_unchanged(solvers: dict[str, LevelSpoonIK]) -> None:
    q = carry_target(10.0, -90.0)
    r = solvers["daqp"].project(q)
    assert isinstance(r, Projection)
    assert r.ok and not r.changed and r.reason == "" and r.iterations == 0
    assert np.array_equal(r.q, q)
    assert r.tilt_before_rad == r.tilt_after_rad == pytest.approx(np.deg2rad(10.0), abs=1e-6)


@pytest.mark.parametrize(("pitch_deg", "yaw_deg"), TILTED)
def test_tilted_target_is_levelled_in_place_on_the_same_branch(
    model: mujoco.MjModel, limits: JointLimits, solvers: dict[str, LevelSpoonIK], pitch_deg: float, yaw_deg: float
) -> None:
    q_t = carry_target(pitch_deg, yaw_deg)
    ik = solvers["daqp"]
    r = ik.project(q_t)
    assert r.ok, r.reason
    assert r.changed and np.all(np.isfinite(r.q))
    assert r.tilt_before_rad == pytest.approx(np.deg2rad(abs(pitch_deg)), abs=1e-6)
    assert r.tilt_after_rad <= TILT_MAX_RAD
    assert ik.tilt_rad(r.q) == pytest.approx(r.tilt_after_rad)
    assert r.tilt_after_rad == pytest.approx(TILT_MAX_RAD - np.deg2rad(1.0), abs=np.deg2rad(0.05))  # aims 1 deg in
    assert np.linalg.norm(tip_position(model, r.q) - tip_position(model, q_t)) == pytest.approx(r.position_error_m)
    assert r.position_error_m < 1e-4  # measured < 0.03 mm; the acceptance tolerance is 2 mm
    assert r.yaw_error_rad < np.deg2rad(0.05)  # measured < 0.002 deg
    assert limits.within_position(r.q)
    assert np.max(np.abs(r.q - q_t)) <= 1.0
    assert 1 <= r.iterations <= 8
    # for an un-rolled dish the fix is a pure pitch: the closed-form IK of the same tip pose at
    # pitch 14 deg nearest q_t is the answer (same branch, smallest dish rotation)
    T_level = tip_pose(
        np.array([*BOWL_XY_M, CARRY_Z_M]), heading(np.deg2rad(yaw_deg)), np.sign(pitch_deg) * np.deg2rad(14.0)
    )
    np.testing.assert_allclose(r.q, ik_closest(T_level, T_TOOL0_TIP, q_t), atol=1e-3)


@pytest.mark.parametrize(("pitch_deg", "yaw_deg"), [(20, -90), (45, -60), (-30, -90), (-45, 0), (30, 0)])
def test_daqp_and_osqp_give_the_same_projection(
    solvers: dict[str, LevelSpoonIK], pitch_deg: float, yaw_deg: float
) -> None:
    q_t = carry_target(pitch_deg, yaw_deg)
    a, b = solvers["daqp"].project(q_t), solvers["osqp"].project(q_t)
    assert a.ok and b.ok, (a.reason, b.reason)
    np.testing.assert_allclose(b.q, a.q, atol=SOLVERS_AGREE_RAD)
    assert b.tilt_after_rad == pytest.approx(a.tilt_after_rad, abs=np.deg2rad(0.01))
    assert abs(b.position_error_m - a.position_error_m) < 1e-4


def test_fix_that_needs_a_far_joint_move_is_refused_as_a_branch_change(
    model: mujoco.MjModel, limits: JointLimits
) -> None:
    q_t = carry_target(-45.0, -90.0)  # tip up 45 deg: levelling it moves a joint ~1.1 rad
    r = LevelSpoonIK(model, limits, TILT_MAX_RAD).project(q_t)
    assert not r.ok and "branch" in r.reason and np.all(np.isfinite(r.q))
    wide = LevelSpoonIK(model, limits, TILT_MAX_RAD, max_joint_change_rad=1.5).project(q_t)
    assert wide.ok, wide.reason
    assert 1.0 < np.max(np.abs(wide.q - q_t)) <= 1.5


@pytest.mark.parametrize(
    "q",
    [
        np.zeros(6),  # arm stretched out horizontally: tip at full reach, dish on its side
        np.array([0.0, -np.pi / 2, 0.0, 0.0, 0.0, 0.0]),  # arm straight up, wrist singular
        np.array([0.0, 0.0, 0.0, 0.0, np.pi / 2, 0.0]),
    ],
)
def test_impossible_request_returns_not_ok_without_raising(solvers: dict[str, LevelSpoonIK], q: np.ndarray) -> None:
    for ik in solvers.values():
        r = ik.project(q)
        assert not r.ok and r.reason and np.all(np.isfinite(r.q))
        assert r.tilt_before_rad > TILT_MAX_RAD


def test_limits_that_forbid_the_fix_return_not_ok_within_limits(model: mujoco.MjModel, limits: JointLimits) -> None:
    q_t = carry_target(30.0, -90.0)
    tight = dataclasses.replace(limits, position_min=q_t - 0.05, position_max=q_t + 0.05)
    r = LevelSpoonIK(model, tight, TILT_MAX_RAD).project(q_t)
    assert not r.ok and "tilt" in r.reason
    assert np.all(np.isfinite(r.q)) and tight.within_position(r.q)
    outside = dataclasses.replace(limits, position_min=q_t + 0.01, position_max=q_t + 0.5)
    r = LevelSpoonIK(model, outside, TILT_MAX_RAD).project(q_t)
    assert not r.ok and "outside the joint position limits" in r.reason and np.array_equal(r.q, q_t)


def test_bad_solver_name_lists_the_valid_ones(model: mujoco.MjModel, limits: JointLimits) -> None:
    with pytest.raises(ValueError, match=r"'daqp', 'osqp'"):
        LevelSpoonIK(model, limits, TILT_MAX_RAD, solver="quadprog")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"tilt_max_rad": 0.0},
        {"tilt_max_rad": 2.0},
        {"tilt_max_rad": float("nan")},
        {"aim_margin_rad": TILT_MAX_RAD},
        {"max_iterations": 0},
        {"position_tolerance_m": -1.0},
        {"max_joint_change_rad": 0.0},
        {"max_step_rad": float("inf")},
    ],
)
def test_bad_parameters_raise_value_error(model: mujoco.MjModel, limits: JointLimits, kwargs: dict) -> None:
    args = {"tilt_max_rad": TILT_MAX_RAD, **kwargs}
    with pytest.raises(ValueError):
        LevelSpoonIK(model, limits, **args)


def test_model_without_six_hinges_is_refused(limits: JointLimits) -> None:
    m = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(ValueError, match="6 hinge joints"):
        LevelSpoonIK(m, limits, TILT_MAX_RAD)


@pytest.mark.parametrize(
    "q",
    [np.zeros(5), np.zeros((2, 6)), [0, 0, 0, 0, 0, float("nan")], [0, 0, 0, float("inf"), 0, 0], "abcdef", None],
)
def test_bad_input_raises_value_error(solvers: dict[str, LevelSpoonIK], q: object) -> None:
    with pytest.raises(ValueError):
        solvers["daqp"].project(q)
    with pytest.raises(ValueError):
        solvers["daqp"].tilt_rad(q)


def test_safety_module_does_not_import_imrl_ctrl_or_policies() -> None:
    tree = ast.parse((ROOT / "safety/level_ik.py").read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not [n for n in names if n.split(".")[0] in ("imrl_ctrl", "policies")]
