"""The emulated UR controller: robot, safety and runtime state, the registers, ur_rtde's control
script as the state machine of its registers (no URScript interpreter), servoJ tracking, stops and
the watchdog, around a MuJoCo world of the UR3e, the table and a bowl.

Everything here runs under one lock held by the caller (``server``): the socket threads write
inputs, the 500 Hz tick advances the state and the physics.

servoJ tracking (the emulator's model, not UR's undisclosed filter): the commanded position
follows the target through a first-order low-pass with time constant ``lookahead_time * 300 /
gain`` (ur_rtde's defaults, 0.1 s and 300, give 0.1 s; 0.03 s and 2000 give 4.5 ms), its speed
clipped to the joint limits times the speed slider and its acceleration to 40 rad/s^2, inside the
joint range; the MuJoCo servo
then tracks the commanded position with its velocity as feed-forward.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.config import RobotConfig
from imrl_ctrl.sim.robot import robot_geoms
from imrl_ctrl.sim.scene import World

FloatArray = NDArray[np.float64]

# robot_mode, safety_mode and runtime_state values (UR_EMULATOR.md section 3)
ROBOT_MODE_RUNNING = 7
SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP, SAFETY_ROBOT_EMERGENCY_STOP = 1, 3, 7
RUNTIME_STOPPED, RUNTIME_PLAYING, RUNTIME_PAUSED = 1, 2, 4
# control script command ids (ur_rtde's RobotCommand)
CMD_NONE, CMD_MOVEJ, CMD_SPEEDJ, CMD_SERVOJ = 0, 1, 9, 11
CMD_SPEEDSTOP, CMD_SERVOSTOP, CMD_PSTOP, CMD_STOPJ, CMD_STOPL, CMD_WATCHDOG, CMD_STOP_SCRIPT = (
    15,
    16,
    31,
    34,
    33,
    35,
    255,
)
#: commands the script runs at once each tick (real-time), not as blocking moves
RT_COMMANDS = frozenset({24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71})
#: ticks of telemetry kept (10 minutes at 500 Hz)
TELEMETRY_ROWS = 300_000
#: the emulated controller's joint acceleration bound on its servo trajectory [rad/s^2] (the
#: emulator's model; above what the safety layer ever asks, 8 / 16)
ACCELERATION_MAX_RAD_S2 = 40.0
#: a contact of the robot with the bowl or the table above this force is a protective stop [N]
CONTACT_STOP_FORCE_N = 50.0


@dataclass
class Registers:
    in_int: list[int] = field(default_factory=lambda: [0] * 48)
    in_double: list[float] = field(default_factory=lambda: [0.0] * 48)
    out_int: list[int] = field(default_factory=lambda: [0] * 48)
    out_double: list[float] = field(default_factory=lambda: [0.0] * 48)


class Controller:
    """One emulated UR controller (see the module docstring). ``tick()`` advances it by ``dt``."""

    def __init__(
        self, world: World, robot: RobotConfig, dt: float = 0.002, on_physics: Callable[[], None] | None = None
    ) -> None:
        """``on_physics``: called after every physics step (the oracle observes the world there)."""
        self.world, self.dt = world, dt
        self.on_physics = on_physics
        self.q_min = np.asarray(robot.position_min_rad, dtype=np.float64)
        self.q_max = np.asarray(robot.position_max_rad, dtype=np.float64)
        self.v_max = np.asarray(robot.velocity_max_rad_s, dtype=np.float64)
        self.reg = Registers()
        self.robot_mode = ROBOT_MODE_RUNNING
        self.safety_mode = SAFETY_NORMAL
        self.runtime_state = RUNTIME_STOPPED
        self.speed_scaling = 1.0
        self.t = 0.0
        self.script_loaded = False
        self.script_frozen = False
        self.executing = False
        self.stop_reason = ""
        q = world.robot.q(world.data)
        self.q_cmd = q.copy()  # the controller's commanded position (what servoJ's filter outputs)
        self.qd_cmd = np.zeros(6)
        self.servo_target: FloatArray | None = None
        self.servo_tau = 0.1
        self.braking: float | None = None  # deceleration of a stop in progress [rad/s^2]
        self.watchdog_period_s: float | None = None
        self.last_input_t = 0.0
        self.pstop_at: float | None = None
        self.stall_until = 0.0
        # observability: per tick (t, q, qd, q_cmd) and robot contacts with bowl or table
        # a ring of the last TELEMETRY_ROWS ticks: t, q (6), qd (6), q_cmd (6); numbers only, so the
        # garbage collector never walks it (a list of lists stalled the tick for tens of ms)
        self._tel = np.zeros((TELEMETRY_ROWS, 19))
        self._tel_n = 0
        self.max_force_n: dict[str, float] = {}
        m = world.model
        spoon, arm = robot_geoms(m)
        self._robot_geoms = {m.geom(n).id: n for n in (*spoon, *arm)}
        bowl_body = m.body("bowl").id
        self._env = {
            g: ("table" if m.geom(g).name == "table" else "bowl")
            for g in range(m.ngeom)
            if int(m.geom_bodyid[g]) == bowl_body or m.geom(g).name == "table"
        }
        self._is_robot = np.zeros(m.ngeom, dtype=bool)
        self._is_robot[list(self._robot_geoms)] = True
        self._is_env = np.zeros(m.ngeom, dtype=bool)
        self._is_env[list(self._env)] = True
        self._force = np.zeros(6)
        self._physics_every = max(1, round(world.dt / dt))
        self._ticks = 0

    # --- inputs ------------------------------------------------------------------------------------
    def apply_inputs(self, values: dict[str, Any]) -> None:
        """An input recipe's data packet: registers (and the speed slider) take effect at once."""
        for name, v in values.items():
            if name.startswith("input_int_register_"):
                self.reg.in_int[int(name.rsplit("_", 1)[1])] = int(v)
            elif name.startswith("input_double_register_"):
                self.reg.in_double[int(name.rsplit("_", 1)[1])] = float(v)
            elif name == "speed_slider_fraction" and values.get("speed_slider_mask", 0):
                self.speed_scaling = min(1.0, max(0.0, float(v)))
        self.last_input_t = self.t

    # --- the script ----------------------------------------------------------------------------------
    def start_script(self) -> None:
        """The control script was uploaded: it (re)starts and plays (unless the robot is stopped)."""
        self.script_loaded = True
        self.executing = False
        self.servo_target = None
        self.watchdog_period_s = None
        if self.safety_mode == SAFETY_NORMAL:
            self.runtime_state = RUNTIME_PLAYING
            self.reg.out_int[0] = 1
            self.reg.out_int[2] = 1

    def stop_script(self, reason: str = "script stopped") -> None:
        """Dashboard ``stop`` or command 255: the program ends and the robot brakes."""
        self.runtime_state = RUNTIME_STOPPED
        self.servo_target = None
        self.executing = False
        self.watchdog_period_s = None
        self._brake(4.0)
        self.stop_reason = reason

    def protective_stop(self, reason: str) -> None:
        """The robot halts; the program pauses until the stop is unlocked on the dashboard."""
        if self.safety_mode == SAFETY_PROTECTIVE_STOP:
            return
        self.safety_mode = SAFETY_PROTECTIVE_STOP
        self.runtime_state = RUNTIME_PAUSED
        self.servo_target = None
        self._halt()
        self.stop_reason = reason

    def emergency_stop(self) -> None:
        self.safety_mode = SAFETY_ROBOT_EMERGENCY_STOP
        self.runtime_state = RUNTIME_STOPPED
        self.servo_target = None
        self._halt()
        self.stop_reason = "emergency stop"

    def unlock_protective_stop(self) -> bool:
        if self.safety_mode != SAFETY_PROTECTIVE_STOP:
            return False
        self.safety_mode = SAFETY_NORMAL
        self.runtime_state = RUNTIME_STOPPED  # the client re-uploads the script (reuploadScript)
        return True

    def _halt(self) -> None:
        self.q_cmd = self.world.robot.q(self.world.data)
        self.qd_cmd = np.zeros(6)
        self.braking = None

    def _brake(self, decel: float) -> None:
        self.servo_target = None
        self.braking = max(decel, 0.1)

    def _process(self, cmd: int) -> None:
        rd = self.reg.in_double
        if cmd == CMD_SERVOJ:
            self.servo_target = np.clip(np.array(rd[0:6]), self.q_min, self.q_max)
            lookahead, gain = rd[9], rd[10]
            self.servo_tau = max(self.dt, lookahead * 300.0 / max(gain, 1.0))
            self.braking = None
        elif cmd in (CMD_SERVOSTOP, CMD_SPEEDSTOP, CMD_STOPL, CMD_STOPJ):
            self._brake(rd[0])
        elif cmd == CMD_WATCHDOG:
            self.watchdog_period_s = 1.0 / rd[0] if rd[0] > 0 else None
            self.last_input_t = self.t
        elif cmd == CMD_PSTOP:
            self.protective_stop("protective stop requested by the client")
        elif cmd == CMD_STOP_SCRIPT:
            self.stop_script("stopScript")
        elif cmd == CMD_MOVEJ:
            self.servo_target = np.clip(np.array(rd[0:6]), self.q_min, self.q_max)
            self.servo_tau = 0.2

    def _script_step(self) -> None:
        if self.runtime_state != RUNTIME_PLAYING or self.script_frozen:
            return
        ri, ro = self.reg.in_int, self.reg.out_int
        cmd = ri[0]
        if cmd in RT_COMMANDS:
            self._process(cmd)
            ro[0] = 1
        elif cmd == CMD_NONE:
            self.executing = False
            ro[0] = 1
        elif not self.executing:
            self._process(cmd)
            self.executing = True
            if cmd != CMD_STOP_SCRIPT:
                ro[0] = 2

    # --- the tick ------------------------------------------------------------------------------------
    def tick(self) -> None:
        """One 2 ms controller period: the script, the watchdog, tracking, physics, stops."""
        self.t += self.dt
        if self.pstop_at is not None and self.t >= self.pstop_at:
            self.pstop_at = None
            self.protective_stop("protective stop injected")
        wd = self.watchdog_period_s
        if wd is not None and self.runtime_state == RUNTIME_PLAYING and self.t - self.last_input_t > wd:
            self.stop_script("RTDE watchdog: no input for longer than its period")
        self._script_step()
        self._track()
        w = self.world
        w.robot.set_servo(w.data, self.q_cmd, self.qd_cmd)
        self._ticks += 1
        if self._ticks % self._physics_every == 0:
            w.step()
            self._check_contacts()
            if self.on_physics is not None:
                self.on_physics()
        q = w.robot.q(w.data)
        if self.safety_mode == SAFETY_NORMAL and ((q < self.q_min).any() or (q > self.q_max).any()):
            self.protective_stop("joint position limit")
        row = self._tel[self._tel_n % TELEMETRY_ROWS]
        row[0] = self.t
        row[1:7], row[7:13], row[13:19] = q, w.robot.dq(w.data), self.q_cmd
        self._tel_n += 1

    def _track(self) -> None:
        dt = self.dt
        vmax = self.v_max * max(self.speed_scaling, 1e-6)
        if self.servo_target is not None and self.safety_mode == SAFETY_NORMAL:
            alpha = 1.0 - math.exp(-dt / self.servo_tau)
            v = np.clip((self.servo_target - self.q_cmd) * alpha / dt, -vmax, vmax)
            dv = ACCELERATION_MAX_RAD_S2 * dt  # a controller does not jump in speed (after a stall, say)
            v = np.clip(v, self.qd_cmd - dv, self.qd_cmd + dv)
            q_new = np.clip(self.q_cmd + v * dt, self.q_min, self.q_max)
            self.qd_cmd = (q_new - self.q_cmd) / dt
            self.q_cmd = q_new
        elif self.braking is not None:
            speed = np.abs(self.qd_cmd)
            dv = self.braking * dt
            self.qd_cmd = np.sign(self.qd_cmd) * np.maximum(speed - dv, 0.0)
            self.q_cmd = np.clip(self.q_cmd + self.qd_cmd * dt, self.q_min, self.q_max)
            if not self.qd_cmd.any():
                self.braking = None
        else:
            self.qd_cmd = np.zeros(6)

    def _check_contacts(self) -> None:
        d, m = self.world.data, self.world.model
        n = d.ncon
        if n == 0:
            return
        g = d.contact.geom[:n]  # food touches food hundreds of times a step: select in numpy first
        robot, env = self._is_robot[g], self._is_env[g]
        for c in np.flatnonzero((robot[:, 0] & env[:, 1]) | (robot[:, 1] & env[:, 0])):
            g1, g2 = int(g[c, 0]), int(g[c, 1])
            link = self._robot_geoms.get(g1) or self._robot_geoms[g2]
            where = self._env.get(g2) or self._env[g1]
            mujoco.mj_contactForce(m, d, int(c), self._force)
            f = abs(float(self._force[0]))
            key = f"{link}-{where}"
            self.max_force_n[key] = max(self.max_force_n.get(key, 0.0), f)
            if f > CONTACT_STOP_FORCE_N and self.safety_mode == SAFETY_NORMAL:
                self.protective_stop(f"contact {key} at {f:.0f} N")

    def telemetry(self, since: float = 0.0) -> list[tuple[float, list[float], list[float], list[float]]]:
        """The kept ticks at or after ``since`` [s], oldest first: (t, q, qd, q_cmd)."""
        n = min(self._tel_n, TELEMETRY_ROWS)
        idx = (np.arange(self._tel_n - n, self._tel_n)) % TELEMETRY_ROWS
        rows = self._tel[idx]
        rows = rows[rows[:, 0] >= since]
        return [(float(r[0]), r[1:7].tolist(), r[7:13].tolist(), r[13:19].tolist()) for r in rows]

    # --- outputs -------------------------------------------------------------------------------------
    def outputs(self, registers: frozenset[str] = frozenset()) -> dict[str, object]:
        """The output variables' values now (an output recipe picks its own); of the registers only
        those named in ``registers`` (the started recipes'), so a tick builds no more than it sends."""
        w = self.world
        q, qd = w.robot.q(w.data), w.robot.dq(w.data)
        tcp = w.data.site_xpos[w.robot.tool0_site]
        safety_bits = 1 << 0
        if self.safety_mode == SAFETY_PROTECTIVE_STOP:
            safety_bits = 1 << 2 | 1 << 10
        elif self.safety_mode == SAFETY_ROBOT_EMERGENCY_STOP:
            safety_bits = 1 << 6 | 1 << 7 | 1 << 10
        out: dict[str, object] = {
            "timestamp": self.t,
            "actual_q": q.tolist(),
            "actual_qd": qd.tolist(),
            "target_q": self.q_cmd.tolist(),
            "target_qd": self.qd_cmd.tolist(),
            "actual_TCP_pose": [*tcp.tolist(), 0.0, 0.0, 0.0],
            "target_TCP_pose": [*tcp.tolist(), 0.0, 0.0, 0.0],
            "robot_mode": self.robot_mode,
            "joint_mode": [253] * 6,
            "safety_mode": self.safety_mode,
            "safety_status": self.safety_mode,
            "runtime_state": self.runtime_state,
            "robot_status_bits": 1 | (2 if self.runtime_state == RUNTIME_PLAYING else 0),
            "safety_status_bits": safety_bits,
            "speed_scaling": self.speed_scaling,
            "target_speed_fraction": self.speed_scaling,
            "actual_execution_time": 0.1,
            "actual_main_voltage": 48.0,
            "actual_robot_voltage": 48.0,
            "joint_temperatures": [30.0] * 6,
        }
        banks: dict[str, list[int] | list[float]] = {
            "output_int_register_": self.reg.out_int,
            "output_double_register_": self.reg.out_double,
            "input_int_register_": self.reg.in_int,
            "input_double_register_": self.reg.in_double,
        }
        for name in registers:
            prefix, _, idx = name.rpartition("_")
            bank = banks.get(prefix + "_")
            if bank is not None:
                out[name] = bank[int(idx)]
        return out
