"""The UR3e-with-spoon model: joint access, the servo, forward and inverse kinematics.

Inverse kinematics is UR3e's closed form (``ur-analytic-ik``, MIT); the MJCF in
``imrl_ctrl/assets/ur3e.xml`` is authored from the same DH parameters and a test checks the
two agree to < 0.1 mm over 500 random configurations.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray
from ur_analytic_ik import ur3e

from imrl_ctrl.types import JOINT_NAMES

N_JOINTS = 6
ROBOT_MJCF = Path(__file__).resolve().parents[1] / "assets" / "ur3e.xml"
#: the robot's root body and the spoon's root body in the MJCF
ROBOT_ROOT_BODY = "base"
SPOON_ROOT_BODY = "spoon"
#: the dish is bent up from the handle by this angle about tool0 y (see assets/ur3e.xml) [rad]
DISH_BEND_RAD = np.deg2rad(50.0)
#: inside of the dish in the dish frame (body ``spoon_dish``): bottom surface at x = 0, walls to
#: x = 0.0095, y in [-0.019, 0.019], z from the back wall (0) to the lip (0.043) [m]
SPOON_DISH_MIN_M = np.array([0.0, -0.019, 0.0])
SPOON_DISH_MAX_M = np.array([0.0095, 0.019, 0.043])
#: dish inner volume [m^3] (43 x 38 x 9.5 mm: about 15.5 ml, a tablespoon)
SPOON_VOLUME_M3 = float(np.prod(SPOON_DISH_MAX_M - SPOON_DISH_MIN_M))
#: half the dish's outside width (its side walls are 1.5 mm thick) [m]
SPOON_DISH_HALF_WIDTH_M = 0.0205


def _subtree(model: mujoco.MjModel, root: int) -> set[int]:
    """Body ids of ``root`` and every body below it."""
    out = {root}
    for b in range(root + 1, model.nbody):  # MuJoCo numbers a parent before its children
        if int(model.body_parentid[b]) in out:
            out.add(b)
    return out


def _moved_by_a_joint(model: mujoco.MjModel, body: int) -> bool:
    """Some joint on the chain from the world to ``body`` moves it."""
    while body > 0:
        if int(model.body_jntnum[body]) > 0:
            return True
        body = int(model.body_parentid[body])
    return False


def robot_geoms(model: mujoco.MjModel) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The robot's geoms read from the MJCF body tree, not from a list: (spoon, arm).

    spoon: every geom of the spoon's body and the bodies below it; arm: every other geom of the
    robot's bodies that a joint moves (the base, fixed on the table, is not an arm link).
    """
    robot = _subtree(model, model.body(ROBOT_ROOT_BODY).id)
    spoon = _subtree(model, model.body(SPOON_ROOT_BODY).id)
    names = [(model.geom(g).name or f"geom_{g}", int(model.geom_bodyid[g])) for g in range(model.ngeom)]
    spoon_g = tuple(n for n, b in names if b in spoon)
    arm_g = tuple(n for n, b in names if b in robot and b not in spoon and _moved_by_a_joint(model, b))
    return spoon_g, arm_g


SPOON_GEOMS_T, ARM_GEOMS_T = robot_geoms(mujoco.MjModel.from_xml_path(str(ROBOT_MJCF)))
SPOON_GEOMS = frozenset(SPOON_GEOMS_T)
#: the arm link geoms, from the MJCF (the safety layer keeps its own list; a test compares the two)
ARM_GEOMS = frozenset(ARM_GEOMS_T)


def _rot_y(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


#: T_tool0_dish: the dish frame in the flange frame
T_TOOL0_DISH = np.eye(4)
T_TOOL0_DISH[:3, :3] = _rot_y(DISH_BEND_RAD)
T_TOOL0_DISH[:3, 3] = [0.0, 0.0, 0.126]
#: the spoon tip (front edge of the dish bottom) lies this far ahead of the dish's back wall [m]
DISH_TIP_FROM_BACK_M = 0.0445
#: T_tool0_tip: the spoon tip, oriented as the dish
T_TOOL0_TIP = T_TOOL0_DISH.copy()
T_TOOL0_TIP[:3, 3] = T_TOOL0_DISH[:3, 3] + T_TOOL0_DISH[:3, :3] @ np.array([0.0, 0.0, DISH_TIP_FROM_BACK_M])


class IKError(RuntimeError):
    """No joint solution reaches the requested pose."""


def _index(ix: NDArray[np.int64]) -> slice | NDArray[np.int64]:
    """``ix`` as a slice when it is a contiguous ascending run (cheaper to index with), else itself."""
    if ix.size and np.array_equal(ix, np.arange(ix[0], ix[0] + ix.size)):
        return slice(int(ix[0]), int(ix[0]) + int(ix.size))
    return ix


class RobotModel:
    """Index bookkeeping of the 6 arm joints and 12 actuators (6 position, 6 velocity) in a model."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in JOINT_NAMES])
        self.vadr = np.array([model.jnt_dofadr[model.joint(n).id] for n in JOINT_NAMES])
        self.pos_act = np.array([model.actuator(n.replace("_joint", "_pos")).id for n in JOINT_NAMES])
        self.vel_act = np.array([model.actuator(n.replace("_joint", "_vel")).id for n in JOINT_NAMES])
        # the same indices as slices where they are contiguous (the servo tick reads and writes them)
        self._q_ix, self._v_ix = _index(self.qadr), _index(self.vadr)
        self._pa_ix, self._va_ix = _index(self.pos_act), _index(self.vel_act)
        self.spoon_body = model.body("spoon").id
        self.dish_body = model.body("spoon_dish").id
        self.tool0_site = model.site("tool0").id
        self.tip_site = model.site("spoon_tip").id

    def q(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """Joint positions, shape (6,), [rad]."""
        return data.qpos[self._q_ix].copy()

    def dq(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """Joint velocities, shape (6,), [rad/s]."""
        return data.qvel[self._v_ix].copy()

    def set_servo(self, data: mujoco.MjData, q: NDArray[np.float64], dq: NDArray[np.float64]) -> None:
        """Command the joint servo: position setpoint q (6,) [rad], velocity feed-forward dq (6,) [rad/s]."""
        data.ctrl[self._pa_ix] = q
        data.ctrl[self._va_ix] = dq

    def teleport(self, data: mujoco.MjData, q: NDArray[np.float64]) -> None:
        """Place the arm at q (6,) [rad] at rest, servo holding there (resets only)."""
        data.qpos[self.qadr] = q
        data.qvel[self.vadr] = 0.0
        self.set_servo(data, q, np.zeros(N_JOINTS))
        mujoco.mj_forward(self.model, data)

    def dish_pose(self, data: mujoco.MjData) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World position (3,) [m] and rotation (3, 3) of the dish frame (body ``spoon_dish``)."""
        return data.xpos[self.dish_body].copy(), data.xmat[self.dish_body].reshape(3, 3).copy()


def fk_tool0(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """T_base_tool0, shape (4, 4), of joint positions q (6,) [rad] (closed form)."""
    return np.asarray(ur3e.forward_kinematics(*[float(v) for v in q]))


def ik_closest(
    T_base_tcp: NDArray[np.float64],
    T_tool0_tcp: NDArray[np.float64],
    q_near: NDArray[np.float64],
    max_step_rad: float | None = None,
) -> NDArray[np.float64]:
    """Joint positions (6,) [rad] that put the tool point ``T_tool0_tcp`` at ``T_base_tcp``: of all
    closed-form solutions (each joint unwrapped to within pi of ``q_near``), the one with the
    smallest largest joint change from ``q_near``.

    Raises IKError when the pose is out of reach, or when ``max_step_rad`` is given and even the
    nearest solution is farther than that (reaching it would swing the arm to another branch).
    """
    sols = ur3e.inverse_kinematics_with_tcp(
        np.ascontiguousarray(T_base_tcp, dtype=np.float64), np.ascontiguousarray(T_tool0_tcp, dtype=np.float64)
    )
    if not sols:
        raise IKError(f"no IK solution for tool point at {np.round(T_base_tcp[:3, 3], 4).tolist()} m")
    qs = np.asarray(sols, dtype=np.float64).reshape(-1, N_JOINTS)
    qs = q_near + (qs - q_near + np.pi) % (2 * np.pi) - np.pi
    qs = qs[np.all(np.isfinite(qs), axis=1)]
    if qs.shape[0] == 0:
        raise IKError("IK returned only non-finite solutions")
    step = np.max(np.abs(qs - q_near), axis=1)
    best = int(np.argmin(step))
    if max_step_rad is not None and step[best] > max_step_rad:
        raise IKError(f"nearest IK solution is {step[best]:.2f} rad away (max {max_step_rad} rad): another arm branch")
    return qs[best]
