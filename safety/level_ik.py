"""Level-spoon projection (pipeline stage 2): keep the spoon's dish (nearly) level while it carries food.

Given a policy joint target q_t (6,) [rad] whose dish tilt exceeds ``tilt_max_rad``, find a nearby
q on the same arm branch that keeps the spoon tip where FK(q_t) puts it, keeps the dish's heading
(yaw of its forward axis), and tilts the dish by at most ``tilt_max_rad``, within the joint
position limits. This is the only module of the project that calls ``mink``.

Formulation (mink differential IK, iterated from q_t):

* The target orientation is built in closed form: the smallest rotation about the horizontal axis
  ``n x z`` that brings the level axis n onto the cone ``tilt = tilt_max - aim_margin`` (for an
  un-rolled dish this is a pure pitch and keeps the heading exactly), then a rotation about world z
  that restores the heading of the dish's forward axis (a rotation about z does not change tilt).
* A ``FrameTask`` on the tip site drives the tip to (FK(q_t) tip position, that orientation); a
  small-cost ``PostureTask`` toward q_t regularizes the steps (near singularities) and keeps the
  iterate on q_t's branch; ``ConfigurationLimit`` carries the ``JointLimits`` position bounds.
  With a 6-joint arm and a 6-D pose target the same-branch solution is unique, so "closest" means
  the smallest change of the dish's orientation, reached from q_t without leaving its branch.
* Each iteration is one Gauss-Newton step (``dt = 1``, task gain 1): ``solve_ik`` then
  ``Configuration.integrate_inplace``; it stops once the pose error is negligible.

The result is accepted (``ok``) only if it is finite, within the position limits, tilts at most
``tilt_max_rad``, keeps the tip within ``position_tolerance_m`` and the heading within
``yaw_tolerance_rad``, and changes no joint by more than ``max_joint_change_rad`` (farther means
another arm branch). ``project`` never raises for a target that is 6 finite numbers.
"""

from __future__ import annotations

import copy
import time
import warnings
from dataclasses import dataclass
from typing import Any

import mink
import mujoco
import numpy as np
from numpy.typing import NDArray
from qpsolvers.warnings import SparseConversionWarning

from safety.kinematics import TIP_SITE, Kinematics
from safety.limits import JointLimits

FloatArray = NDArray[np.float64]

#: QP solvers this module supports, with the keyword arguments it passes them through qpsolvers.
#: osqp at its default tolerances (1e-3) ends up to 0.06 rad off daqp's projection (and fails the
#: bound); at 1e-9 it agrees to ~1e-8 rad (tests/unit/test_level_ik.py). Polishing adds nothing at
#: these tolerances and prints "Polishing not needed" from C on every solve, so it is off.
SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "daqp": {},
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": False, "max_iter": 20000, "raise_error": False},
}
#: the dish's forward axis (toward the tip) in the spoon_dish body frame
FORWARD_AXIS_LOCAL = (0.0, 0.0, 1.0)
#: heading is undefined when the forward axis is this close to vertical (|horizontal part| below it)
_HEADING_EPS = 1e-6
#: iteration stops once the tip is this close to its target [m] and the orientation this close [rad]
#: (the posture task biases the fixed point by about 1e-5 m, so tighter would only burn iterations)
_CONVERGED_POSITION_M = 2e-5
_CONVERGED_ORIENTATION_RAD = 1e-4


@dataclass(frozen=True)
class Projection:
    """Outcome of ``LevelSpoonIK.project``.

    ``q`` (6,) [rad] is the projected target (the input itself when ``changed`` is False). When
    ``ok`` is False the bound, the position/heading tolerance, the limits or the branch check
    failed: ``reason`` says which, with numbers, and ``q`` is the last finite iterate (the input when
    there is none) for diagnosis only; it must not be sent as a level target.
    """

    q: FloatArray
    changed: bool
    ok: bool
    reason: str
    tilt_before_rad: float
    tilt_after_rad: float
    position_error_m: float  # |tip(q) - tip(q_target)|
    yaw_error_rad: float  # |heading(q) - heading(q_target)|, wrapped to [0, pi]
    iterations: int


class LevelSpoonIK:
    """Projects joint targets (6,) [rad] onto "dish tilt <= tilt_max_rad" with mink differential IK.

    Args:
        model: the robot MJCF model (exactly 6 hinge joints, qpos = q); a private copy is made and
            its joint ranges are set to ``limits``' position bounds.
        limits: joint limits; only ``position_min`` / ``position_max`` (margin included) are used.
        tilt_max_rad: the bound on the angle between the dish's opening normal and world +z, in (0, pi/2).
        solver: QP solver, one of ``SOLVER_OPTIONS`` ("daqp", "osqp").
        aim_margin_rad: the projection aims at ``tilt_max_rad - aim_margin_rad`` so the bound holds with room.
        max_iterations: at most this many IK steps per projection.
        position_tolerance_m: largest accepted tip displacement.
        max_joint_change_rad: largest accepted |q - q_target| per joint (beyond: another arm branch).
        yaw_tolerance_rad: largest accepted change of the dish's heading.
        posture_cost: cost of the posture task toward q_target [1/rad] (frame task costs are 1 /m and 1 /rad).
        max_step_rad: trust region: no joint moves more than this in one IK iteration (full Gauss-Newton
            steps of a 30 deg correction overshoot and wander off the branch).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        limits: JointLimits,
        tilt_max_rad: float,
        *,
        solver: str = "daqp",
        aim_margin_rad: float = float(np.deg2rad(1.0)),
        max_iterations: int = 8,
        position_tolerance_m: float = 0.002,
        max_joint_change_rad: float = 1.0,
        yaw_tolerance_rad: float = float(np.deg2rad(1.0)),
        posture_cost: float = 1e-3,
        max_step_rad: float = 0.3,
    ) -> None:
        if solver not in SOLVER_OPTIONS:
            raise ValueError(f"unknown QP solver {solver!r}: use one of {sorted(SOLVER_OPTIONS)}")
        if not (np.isfinite(tilt_max_rad) and 0.0 < tilt_max_rad < np.pi / 2):
            raise ValueError(f"tilt_max_rad must lie in (0, pi/2), got {tilt_max_rad}")
        if not (np.isfinite(aim_margin_rad) and 0.0 <= aim_margin_rad < tilt_max_rad):
            raise ValueError(f"aim_margin_rad must lie in [0, tilt_max_rad={tilt_max_rad}), got {aim_margin_rad}")
        if int(max_iterations) != max_iterations or max_iterations < 1:
            raise ValueError(f"max_iterations must be a positive integer, got {max_iterations}")
        for name, value in (
            ("position_tolerance_m", position_tolerance_m),
            ("max_joint_change_rad", max_joint_change_rad),
            ("yaw_tolerance_rad", yaw_tolerance_rad),
            ("max_step_rad", max_step_rad),
        ):
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not (np.isfinite(posture_cost) and posture_cost >= 0.0):
            raise ValueError(f"posture_cost must be >= 0, got {posture_cost}")
        if model.nq != 6 or model.nv != 6 or model.njnt != 6 or np.any(model.jnt_type != mujoco.mjtJoint.mjJNT_HINGE):
            raise ValueError(
                f"the robot model must have exactly 6 hinge joints (the UR joints), got njnt={model.njnt}, "
                f"nq={model.nq}, nv={model.nv}: load the arm-and-spoon MJCF (imrl_ctrl/assets/ur3e.xml)"
            )

        self.limits = limits
        self.tilt_max_rad = float(tilt_max_rad)
        self.tilt_aim_rad = float(tilt_max_rad - aim_margin_rad)
        self.solver = solver
        self.max_iterations = int(max_iterations)
        self.position_tolerance_m = float(position_tolerance_m)
        self.max_joint_change_rad = float(max_joint_change_rad)
        self.yaw_tolerance_rad = float(yaw_tolerance_rad)
        self._solver_options = dict(SOLVER_OPTIONS[solver])

        m = copy.deepcopy(model)
        m.jnt_range[:6, 0] = limits.position_min
        m.jnt_range[:6, 1] = limits.position_max
        m.jnt_limited[:6] = 1
        self.model = m
        self._kin = Kinematics(m)  # FK for checks, on its own MjData
        self._forward_local = np.asarray(FORWARD_AXIS_LOCAL, dtype=np.float64)
        self._tip_site_id = self._kin.tip_site_id

        self._configuration = mink.Configuration(m)
        self._frame_task = mink.FrameTask(TIP_SITE, "site", position_cost=1.0, orientation_cost=1.0)
        self._posture_task = mink.PostureTask(m, cost=posture_cost)
        self._tasks: list[mink.Task] = [self._frame_task, self._posture_task]
        joint_names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(6)]
        # with dt = 1 a velocity bound is a bound on each iteration's step: a trust region [rad]
        step_limit = mink.VelocityLimit(m, {name: float(max_step_rad) for name in joint_names})
        self._limits: list[mink.Limit] = [mink.ConfigurationLimit(m, gain=0.95), step_limit]

    # ----------------------------------------------------------------------------------------------
    def tilt_rad(self, q: object) -> float:
        """Dish tilt [rad] at joint positions q (6,): angle between its opening normal and world +z."""
        self._kin.forward(_as_q(q, "q"))
        return self._kin.tilt_rad()

    def project(self, q_target: object) -> Projection:
        """Project q_target (6,) [rad] onto tilt <= tilt_max_rad (see the module docstring).

        Raises ValueError only when q_target is not 6 finite numbers.
        """
        q_t = _as_q(q_target, "q_target")
        p_t, n_t, f_t, R_site_t = self._pose(q_t)
        tilt0 = _tilt(n_t)
        if tilt0 <= self.tilt_max_rad:
            return Projection(q_t, False, True, "", tilt0, tilt0, 0.0, 0.0, 0)
        if not self.limits.within_position(q_t):
            return Projection(
                q_t, False, False, "the target is outside the joint position limits: cannot project it",
                tilt0, tilt0, 0.0, 0.0, 0,
            )  # fmt: skip

        R_fix = self._level_rotation(n_t, f_t)
        heading_t = _heading(f_t)
        if heading_t is None:  # forward axis vertical: keep the heading the level rotation gives
            heading_t = _heading(R_fix @ f_t)
        target = mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(R_fix @ R_site_t), p_t)
        self._frame_task.set_target(target)
        self._posture_task.set_target(q_t)
        cfg = self._configuration
        cfg.update(q_t)

        failure = ""
        iterations = 0
        for _ in range(self.max_iterations):
            try:
                with warnings.catch_warnings():
                    # mink builds dense matrices; qpsolvers warns on every osqp call when it converts them
                    warnings.simplefilter("ignore", SparseConversionWarning)
                    v = mink.solve_ik(cfg, self._tasks, 1.0, self.solver, limits=self._limits, **self._solver_options)
            except mink.NoSolutionFound:
                failure = f"QP solver {self.solver} found no solution at iteration {iterations + 1}"
                break
            if not np.all(np.isfinite(v)):
                failure = f"QP solver {self.solver} returned a non-finite step at iteration {iterations + 1}"
                break
            cfg.integrate_inplace(v, 1.0)
            iterations += 1
            e = self._frame_task.compute_error(cfg)
            if np.linalg.norm(e[:3]) < _CONVERGED_POSITION_M and np.linalg.norm(e[3:]) < _CONVERGED_ORIENTATION_RAD:
                break

        q = cfg.q[:6].copy()
        if not np.all(np.isfinite(q)):
            q = q_t.copy()
            failure = failure or "the IK iterate became non-finite"
        p, n, f, _ = self._pose(q)
        tilt1 = _tilt(n)
        pos_err = float(np.linalg.norm(p - p_t))
        heading = _heading(f)
        yaw_err = 0.0 if heading is None or heading_t is None else abs(_wrap(heading - heading_t))
        dq_max = float(np.max(np.abs(q - q_t)))

        problems = [failure] if failure else []
        if tilt1 > self.tilt_max_rad:
            problems.append(f"tilt {np.rad2deg(tilt1):.2f} deg > max {np.rad2deg(self.tilt_max_rad):.2f} deg")
        if pos_err > self.position_tolerance_m:
            problems.append(f"tip moved {pos_err * 1e3:.2f} mm > {self.position_tolerance_m * 1e3:.2f} mm")
        if yaw_err > self.yaw_tolerance_rad:
            problems.append(
                f"heading changed {np.rad2deg(yaw_err):.2f} deg > {np.rad2deg(self.yaw_tolerance_rad):.2f} deg"
            )
        if not self.limits.within_position(q):
            problems.append("result outside the joint position limits")
        if dq_max > self.max_joint_change_rad:
            problems.append(
                f"a joint moved {dq_max:.3f} rad > {self.max_joint_change_rad:.3f} rad (would change arm branch)"
            )
        reason = "; ".join(problems)
        if reason:
            reason += f" after {iterations} iteration(s)"
        return Projection(
            q, bool(not np.array_equal(q, q_t)), not problems, reason, tilt0, tilt1, pos_err, yaw_err, iterations
        )

    # ----------------------------------------------------------------------------------------------
    def _pose(self, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Tip position (3,), level axis (3,), forward axis (3,) and tip-site rotation (3, 3) at q."""
        self._kin.forward(q)
        d = self._kin.data
        R_dish = d.xmat[self._kin.level_body_id].reshape(3, 3)
        R_site = d.site_xmat[self._tip_site_id].reshape(3, 3).copy()
        return self._kin.tip_position(), R_dish @ self._kin.level_axis_local, R_dish @ self._forward_local, R_site

    def _level_rotation(self, n: FloatArray, f: FloatArray) -> FloatArray:
        """World rotation (3, 3) taking the level axis n (3,) onto the tilt_aim cone, heading of f (3,) kept."""
        z = np.array([0.0, 0.0, 1.0])
        k = np.cross(n, z)
        if np.linalg.norm(k) < 1e-9:  # n points straight down: pitch about the axis across the heading
            k = np.cross(z, f)
            if np.linalg.norm(k) < 1e-9:
                k = np.array([1.0, 0.0, 0.0])
        k /= np.linalg.norm(k)
        R1 = _axis_angle(k, _tilt(n) - self.tilt_aim_rad)
        h0, h1 = _heading(f), _heading(R1 @ f)
        if h0 is None or h1 is None:
            return R1
        return _axis_angle(z, _wrap(h0 - h1)) @ R1


def _as_q(q: object, name: str) -> FloatArray:
    try:
        a = np.array(q, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be 6 joint angles [rad], got {q!r}") from exc
    if a.shape != (6,):
        raise ValueError(f"{name} must have shape (6,) (one angle per UR joint), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN or inf), got {a.tolist()}")
    return a


def _tilt(n: FloatArray) -> float:
    return float(np.arccos(np.clip(n[2] / np.linalg.norm(n), -1.0, 1.0)))


def _heading(f: FloatArray) -> float | None:
    """Yaw [rad] of the horizontal part of f (3,), None when f is (nearly) vertical."""
    if np.hypot(f[0], f[1]) < _HEADING_EPS:
        return None
    return float(np.arctan2(f[1], f[0]))


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2.0 * np.pi) - np.pi)


def _axis_angle(k: FloatArray, angle: float) -> FloatArray:
    """Rotation matrix (3, 3) of ``angle`` [rad] about unit axis k (3,) (Rodrigues)."""
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


__all__ = ["SOLVER_OPTIONS", "LevelSpoonIK", "Projection"]


def bare_solve_seconds(ik: LevelSpoonIK, q: object, n: int = 300) -> FloatArray:
    """Wall time [s] of n bare ``mink.solve_ik`` calls (this IK's tasks, limits and solver, one QP
    each, no iteration) from configuration q (6,): the library's own cost, for benchmarks."""
    cfg = ik._configuration
    cfg.update(_as_q(q, "q"))
    ik._posture_task.set_target(cfg.q)
    ik._frame_task.set_target_from_configuration(cfg)
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        mink.solve_ik(cfg, ik._tasks, 1.0, ik.solver, limits=ik._limits, **ik._solver_options)
        out[i] = time.perf_counter() - t0
    return out
