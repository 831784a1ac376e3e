"""Running a policy on a UR over RTDE (a real robot or ``imrl-ursim``): the realtime executor with
the servo loop in its own process driving the RTDE backend, observations from the robot's state.

The scene the safety layer guards is configured, not sensed: the bowl (its config and its pose,
``sim.bowl_position_m`` on the table at ``sim.table_height_m``, in the robot's base frame). The
robot's side of the state comes from the receive interface. A privileged policy (the scripted
expert) is given that configured bowl with a virtual fill of the configured food: its motions are
the scoops it would make (cereal when the food is ``none``); nothing is scored, since nobody here
can see the food.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.backends.base import BackendError
from imrl_ctrl.backends.rtde import ROBOT_MODE_RUNNING, rtde_backend_factory
from imrl_ctrl.camera import CameraError, CameraPair
from imrl_ctrl.config import BowlConfig, FoodConfig, RobotConfig, RtdeConfig, RunConfig, load_food
from imrl_ctrl.episode import home_q
from imrl_ctrl.executor import State
from imrl_ctrl.homing import ReturnHome
from imrl_ctrl.realtime import RealtimeExecutor
from imrl_ctrl.safety_layer import build_pipeline
from imrl_ctrl.sim.foods import place_particles
from imrl_ctrl.sim.metrics import ScoopResult
from imrl_ctrl.sim.privileged import SimPrivileged
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.telemetry import Telemetry
from imrl_ctrl.types import JOINT_NAMES, BackendInfo, Observation, Policy, RobotState, Setpoint, frozen_array

FloatArray = NDArray[np.float64]
#: the virtual fill the expert aims at when the food is ``none`` (it needs food to plan a scoop)
VIRTUAL_FOOD = "cereal"


@dataclass(frozen=True)
class StateSnapshot:
    t: float
    q: FloatArray
    dq: FloatArray


def decode_state(t: float, payload: FloatArray) -> StateSnapshot:
    """The servo's state message (q, dq) as a snapshot."""
    return StateSnapshot(t, np.array(payload[:6]), np.array(payload[6:12]))


class StateObserver:
    """Observations of a robot from its measured state: joints and their history, and with
    ``cameras`` the wrist and environment frames grabbed when observed. The privileged part is the
    configured bowl with a virtual fill (for the scripted expert). ``capture`` reads ``source``
    (the realtime executor instead decodes the servo's state messages)."""

    def __init__(
        self, source: Any, privileged: SimPrivileged | None, k: int = 1, cameras: CameraPair | None = None
    ) -> None:
        self.source, self.privileged, self.k, self.cameras = source, privileged, k, cameras
        self._hist: list[FloatArray] = []

    def reset(self) -> None:
        self._hist.clear()
        if self.cameras is not None:
            self.cameras.reset()

    def capture(self) -> StateSnapshot:
        st = self.source.read_state()
        return StateSnapshot(st.t, np.array(st.q), np.array(st.dq))

    def observe(self, snap: StateSnapshot) -> Observation:
        self._hist.append(snap.q)
        del self._hist[: -self.k]
        hist = np.array([self._hist[0]] * (self.k - len(self._hist)) + self._hist)
        frames = None if self.cameras is None else self.cameras.frames(snap.t)
        return Observation(t=snap.t, q=snap.q, dq=snap.dq, q_history=hist, frames=frames, privileged=self.privileged)


class RtdeStateReader:
    """The receive interface alone, for the policy side (the control interface belongs to the servo
    process): ``read_state`` gives the start pose. Commands are refused."""

    def __init__(self, cfg: RtdeConfig) -> None:
        import rtde_receive

        self.info = BackendInfo("ur_rtde", 6, JOINT_NAMES, 1.0 / cfg.servo_hz)
        try:
            self.r = rtde_receive.RTDEReceiveInterface(cfg.host, float(cfg.servo_hz))
        except RuntimeError as err:
            raise BackendError(f"cannot connect to the UR controller at {cfg.host}: {err}") from None

    def __enter__(self) -> RtdeStateReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.r.disconnect()

    def read_state(self) -> RobotState:
        if not self.r.isConnected():
            raise BackendError("lost the connection to the UR controller")
        q = frozen_array(np.array(self.r.getActualQ()), (6,))
        dq = frozen_array(np.array(self.r.getActualQd()), (6,))
        mode = int(self.r.getRobotMode())
        fault = None if mode == ROBOT_MODE_RUNNING else f"robot mode {mode} (not running)"
        return RobotState(float(self.r.getTimestamp()), q, dq, bool(self.r.isProtectiveStopped()), fault)

    def command(self, sp: Setpoint) -> Setpoint:
        raise BackendError("the policy side does not command the robot (the servo process does)")

    def stop(self, reason: str) -> None:
        del reason


@dataclass
class UrRun:
    """``scoops``: how many ran to their end; ``results``: their scores, where a judge saw the food
    (the emulator's), else empty."""

    scoops: int
    executor_state: str
    fault: str | None
    wall_seconds: float
    connect_seconds: float
    results: list[ScoopResult] = field(default_factory=list)
    frame_ages_s: list[tuple[float, float]] = field(default_factory=list)


def scene_geometry(cfg: RunConfig, bowl: BowlConfig) -> World:
    """The configured scene as geometry (never stepped): the bowl's mesh and pose for the layer."""
    return World(SceneSpec(bowl, load_food("none"), cfg.fill_fraction, cfg.seed, cfg.sim))


def virtual_fill(cfg: RunConfig, food: FoodConfig, geo: World) -> SimPrivileged:
    """The configured bowl with food placed as the sim would (not simulated): what the scripted
    expert aims at on a robot (cereal when ``food`` is none)."""
    aimed = food if food.name != "none" else load_food(VIRTUAL_FOOD)
    virtual = place_particles(aimed, geo.bowl, cfg.fill_fraction, np.random.default_rng(cfg.seed))
    origin = geo.bowl_origin_m
    return SimPrivileged(0.0, virtual.positions_m + origin, virtual.radii_m, geo.bowl, origin, aimed)


def open_cameras(rtde: RtdeConfig) -> CameraPair | None:
    """The frame sources ``rtde.camera`` names (None for ``none``); raises CameraError."""
    if rtde.camera == "none":
        return None
    from imrl_ctrl.ursim.frames import UrsimCamera

    wrist = UrsimCamera(rtde.host, "wrist_cam", rtde.camera_port)
    try:
        env = UrsimCamera(rtde.host, "env_cam", rtde.camera_port, depth=True)  # RGB-D, as an anchored policy needs
    except CameraError:
        wrist.close()
        raise
    pair = CameraPair(wrist, env, max_age_s=rtde.max_frame_age_s)
    try:
        for cam in (wrist, env):
            cam.grab()  # the first frame starts the emulator's renderer process (seconds): not in the loop
    except CameraError:
        pair.close()
        raise
    return pair


@contextmanager
def run_sensors(rtde: RtdeConfig, *, frames: bool, score: bool) -> Iterator[tuple[CameraPair | None, Any]]:
    """A run's cameras (``frames``: those ``rtde.camera`` names) and the emulator's judge
    (``score``: ``UrsimJudge`` at ``rtde.host``), or None each; closed when the run is over.
    Raises CameraError, or RuntimeError / OSError for a judge it cannot reach."""
    with ExitStack() as stack:
        cameras = open_cameras(rtde) if frames else None
        if cameras is not None:
            stack.callback(cameras.close)
        judge = None
        if score:
            from imrl_ctrl.ursim.client import UrsimJudge

            judge = UrsimJudge(rtde.host)
            stack.callback(judge.close)
        yield cameras, judge


def run_ur_scoops(
    cfg: RunConfig,
    rtde: RtdeConfig,
    bowl: BowlConfig,
    food: FoodConfig,
    robot: RobotConfig,
    policy: Policy,
    telemetry: Telemetry,
    *,
    max_wall_s: float | None = None,
    on_scoop: Callable[[int, float], None] | None = None,
    on_executor: Callable[[Any], None] | None = None,
    move_home: bool = False,
    cameras: CameraPair | None = None,
    judge: Any = None,
) -> UrRun:
    """Run ``cfg.scoops`` scoops of ``policy`` on the robot at ``rtde.host`` through the safety
    layer, the servo loop streaming servoJ from its own process. The robot must start within
    ``rtde.start_tolerance_rad`` of home, unless ``move_home``: then the first motion takes it
    there, planned and certified by the layer like any target. ``cameras``: the frames a learned
    policy sees. ``judge``: scores each scoop after its hold (``begin()`` / ``end(i, completed=,
    policy_phase=)``, as ``sim.metrics.ScoopJudge``; the emulator's is ``UrsimJudge``)."""
    wall0 = time.perf_counter()
    geo = scene_geometry(cfg, bowl)
    home = home_q(geo, robot)
    priv = virtual_fill(cfg, food, geo)
    origin = geo.bowl_origin_m
    policy = ReturnHome(policy, home)
    ex_cfg = cfg.executor
    dt, period = 1.0 / ex_cfg.servo_hz, 1.0 / ex_cfg.policy_hz
    pipeline = build_pipeline(cfg.safety, robot, geo.bowl, origin, cfg.sim.table_height_m, dt, period)
    t_conn = time.perf_counter()
    reader = RtdeStateReader(rtde)
    connect_s = time.perf_counter() - t_conn
    ex = RealtimeExecutor(
        reader,
        rtde_backend_factory(rtde, None if move_home else home),
        None,
        policy,
        StateObserver(reader, priv, cameras=cameras),
        pipeline,
        ex_cfg,
        telemetry,
        decode_state,
        snapshot_size=0,
    )
    if on_executor is not None:
        on_executor(ex)
    n = 0
    results: list[ScoopResult] = []
    with reader:
        ex.start()
        loop0 = time.perf_counter()  # max_wall_s counts the scoops, not the start (a gc pass, the servo's spawn)
        try:
            for i in range(cfg.scoops):
                if ex.state is not State.RUNNING:
                    break
                if judge is not None and not _judged(telemetry, ex, judge.begin)[0]:
                    break
                ex.new_segment(seed=cfg.seed * 10_000 + i)
                timeout = cfg.scoop_timeout_s
                if max_wall_s is not None:
                    left = max_wall_s - (time.perf_counter() - loop0)
                    if left <= 0:
                        break
                    timeout = min(timeout, left)
                seg = ex.run_until(lambda t: bool(t is not None and t.done), timeout)
                if judge is not None:  # scored after the hold, the spoon still, as in sim (a fault: incomplete)
                    completed = seg.reason == "done"
                    if seg.reason != "fault":
                        completed = completed and ex.run_until(lambda _t: False, cfg.metrics.hold_s).reason != "fault"
                    phase = seg.last_target.phase if seg.last_target else ""
                    ok, res = _judged(telemetry, ex, judge.end, i, completed=completed, policy_phase=phase)
                    if not ok:
                        break
                    results.append(res)
                    telemetry.event(ex.now(), "scoop", **results[-1].as_dict())
                if seg.reason == "fault":
                    break
                n += 1
                if on_scoop is not None:
                    on_scoop(i, time.perf_counter() - loop0)
        finally:
            ex.stop()  # always: the robot stopped, the servo process finished
        state, fault = ex.state.value, ex.fault
    ages = list(cameras.ages_s) if cameras is not None else []
    return UrRun(n, state, fault, time.perf_counter() - wall0, connect_s, results, ages)


def _judged(telemetry: Telemetry, ex: Any, call: Callable[..., Any], *args: Any, **kw: Any) -> tuple[bool, Any]:
    """(True, ``call(*args, **kw)``) to the judge; (False, None) and an event when the judge, the
    emulator, is gone: the run then stops and keeps the scores it has."""
    try:
        return True, call(*args, **kw)
    except (OSError, RuntimeError) as err:
        telemetry.event(ex.now(), "judge_lost", error=str(err))
        return False, None


def run_expert(
    host: str,
    scoops: int,
    on_executor: Callable[[Any], None] | None = None,
    move_home: bool = False,
    safety: str = "default",
) -> tuple[UrRun, Telemetry]:
    """The scripted expert's scoops on the robot at ``host`` with the default configs (benchmarks and
    tests); ``safety``: the safety config's name or path."""
    from imrl_ctrl.config import load_bowl, load_robot, load_run
    from imrl_ctrl.policy_factory import make_policy

    overrides = {"realtime": True, "scoops": scoops, "food": "none", "policy": "expert", "safety": safety}
    cfg = load_run("default", overrides)
    policy, _ = make_policy("expert", cfg.executor.policy_hz, 0)
    tel = Telemetry()
    run = run_ur_scoops(
        cfg, RtdeConfig(host=host), load_bowl(cfg.bowl), load_food(cfg.food), load_robot(), policy, tel,
        on_executor=on_executor, move_home=move_home,
    )  # fmt: skip
    return run, tel


def report_servo_pid(conn: Any) -> Callable[[Any], None]:
    """An ``on_executor`` that sends the servo process's pid over ``conn`` once it runs."""
    import threading

    def report(ex: Any) -> None:
        def wait() -> None:
            while ex._proc is None:
                time.sleep(0.01)
            conn.send(ex._proc.pid)

        threading.Thread(target=wait, daemon=True).start()

    return report


def run_expert_reporting_servo(
    host: str, conn: Any, safety: str = "default"
) -> None:  # pragma: no cover - a process that gets killed
    """A process's target: the expert's scoops on ``host``, the servo's pid sent over ``conn``."""
    run_expert(host, 5, report_servo_pid(conn), move_home=True, safety=safety)
