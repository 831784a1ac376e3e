"""MuJoCo backend: the simulated UR3e behind the Backend protocol, and its observation source.

Time is the world's: ``SimClock(world)`` steps physics when the executor sleeps, so a setpoint
commanded at one tick acts until the next (as on a real servo). Physics may step at the servo
period or at a divisor of the servo rate (a physics step of 2 or 4 ms with a 2 ms servo).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from types import TracebackType
from typing import Self

import mujoco
import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.backends.base import BackendError
from imrl_ctrl.camera import FrameHistory
from imrl_ctrl.sim.cameras import CAMERAS, Cameras, camera_model
from imrl_ctrl.sim.privileged import SimPrivileged
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.types import JOINT_NAMES, BackendInfo, CameraModel, Observation, RobotState, Setpoint, frozen_array


class MujocoBackend:
    def __init__(self, world: World, servo_period_s: float) -> None:
        ratio = servo_period_s / world.dt
        if abs(ratio - round(ratio)) > 1e-6 and abs(1 / ratio - round(1 / ratio)) > 1e-6:
            raise BackendError(
                f"physics step {world.dt} s must divide the servo period {servo_period_s} s or be a multiple of it"
            )
        self.world = world
        self.info = BackendInfo("mujoco", 6, JOINT_NAMES, servo_period_s)
        self.stopped_reason: str | None = None
        self.protective_stop = False
        self.commands = 0

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop("backend closed")

    def read_state(self) -> RobotState:
        d = self.world.data
        r = self.world.robot
        q, dq = r.q(d), r.dq(d)  # copies
        q.setflags(write=False)
        dq.setflags(write=False)
        return RobotState(float(d.time), q, dq, self.protective_stop, self.stopped_reason)

    def command(self, sp: Setpoint) -> Setpoint:
        if self.stopped_reason is not None or self.protective_stop:
            return Setpoint.hold(sp.t, self.world.robot.q(self.world.data))
        if not math.isfinite(float(sp.q.sum() + sp.dq.sum())):
            raise BackendError("refusing a non-finite setpoint")
        self.world.robot.set_servo(self.world.data, np.asarray(sp.q), np.asarray(sp.dq))
        self.commands += 1
        return sp

    def stop(self, reason: str) -> None:
        """Hold the measured position at zero velocity (idempotent; the first reason is kept)."""
        if self.stopped_reason is None:
            self.stopped_reason = reason
        d, r = self.world.data, self.world.robot
        r.set_servo(d, r.q(d), np.zeros(6))

    def trigger_protective_stop(self) -> None:
        """Simulate a UR protective stop: the robot halts and ignores setpoints until cleared."""
        self.protective_stop = True
        d, r = self.world.data, self.world.robot
        r.set_servo(d, r.q(d), np.zeros(6))

    def clear_protective_stop(self) -> None:
        self.protective_stop = False


@dataclass(frozen=True)
class Snapshot:
    """A copy of the simulator state taken in the servo loop (cheap), observed in any thread."""

    t: float
    qpos: NDArray[np.float64]
    qvel: NDArray[np.float64]
    active: NDArray[np.bool_]


class SimObserver:
    """Builds Observations from snapshots: joint history, camera frames (when asked for) and
    the privileged ground truth. Renders from its own MjData, with one renderer per thread.

    ``masks``: with the frames, also render each camera's ground-truth target-food mask (the food
    still in the world at the snapshot) into ``SimPrivileged.food_masks``; needs ``frames``.
    """

    def __init__(self, world: World, k: int = 1, frames: bool = False, size: int = 128, masks: bool = False) -> None:
        if k < 1:
            raise ValueError(f"frame/joint history k must be >= 1, got {k}")
        if masks and not frames:
            raise ValueError("food masks are rendered with the frames: masks=True needs frames=True")
        self.world = world
        self.k = k
        self.frames = frames
        self.masks = masks
        self.size = size
        self._data = mujoco.MjData(world.model)
        self._local = threading.local()
        self._q_hist: list[NDArray[np.float64]] = []
        self._frames = FrameHistory(k)
        self._env_camera: CameraModel | None = None

    def reset(self) -> None:
        self._q_hist.clear()
        self._frames.clear()

    def capture(self) -> Snapshot:
        d = self.world.data
        return Snapshot(float(d.time), d.qpos.copy(), d.qvel.copy(), self.world.active.copy())

    def _cameras(self) -> Cameras:
        cams: Cameras | None = getattr(self._local, "cams", None)
        if cams is None:
            cams = Cameras(self.world.model, self.size)
            self._local.cams = cams
        return cams

    def _pose(self, snap: Snapshot) -> mujoco.MjData:
        d = self._data
        d.qpos[:] = snap.qpos
        d.qvel[:] = snap.qvel
        mujoco.mj_forward(self.world.model, d)
        return d

    def render(self, snap: Snapshot) -> dict[str, NDArray[np.uint8]]:
        """RGB (H, W, 3) uint8 per camera."""
        d, cams = self._pose(snap), self._cameras()
        return {c: cams.render(d, c) for c in CAMERAS}

    def observe(self, snap: Snapshot) -> Observation:
        w = self.world
        q = snap.qpos[w.robot.qadr].copy()
        self._q_hist = ([*self._q_hist, q])[-self.k :]
        q_hist = np.stack([self._q_hist[0]] * (self.k - len(self._q_hist)) + self._q_hist)
        frames = None
        masks = None
        if self.frames:  # both cameras' colour, the environment camera's depth, and its calibration
            d, cams = self._pose(snap), self._cameras()
            imgs = {c: cams.render(d, c) for c in CAMERAS}
            if self.masks:
                ids = w.food_geom_ids(snap.active)
                masks = {c: cams.render_mask(d, c, ids) for c in CAMERAS}
            if self._env_camera is None:  # fixed to the world: calibrated once
                self._env_camera = camera_model(w.model, d, "env_cam", self.size)
            frames = self._frames.push(imgs["wrist_cam"], imgs["env_cam"], snap.t,
                                       env_depth=cams.render_depth(d, "env_cam"), env_camera=self._env_camera)
        pos = snap.qpos[w.particle_qpos_index].reshape(-1, 3)[snap.active]
        priv = SimPrivileged(
            t=snap.t,
            particles_m=pos,
            radii_m=w.particles.radii_m[snap.active],
            bowl=w.bowl,
            bowl_origin_m=w.bowl_origin_m,
            food=w.scene.food,
            food_masks=masks,
        )
        return Observation(
            t=snap.t,
            q=frozen_array(q),
            dq=frozen_array(snap.qvel[w.robot.vadr]),
            q_history=frozen_array(q_hist),
            frames=frames,
            privileged=priv,
        )


def snapshot_size(world: World) -> int:
    """Floats in a packed snapshot: qpos, qvel, the particles' active flags."""
    return int(world.model.nq + world.model.nv + world.particle_count)


def snapshot_decoder(world: World) -> Callable[[float, NDArray[np.float64]], Snapshot]:
    """Unpacks what the servo process publishes (time [s], qpos | qvel | active) into a Snapshot."""
    nq, nv = int(world.model.nq), int(world.model.nv)

    def decode(t: float, payload: NDArray[np.float64]) -> Snapshot:
        return Snapshot(t, payload[:nq].copy(), payload[nq : nq + nv].copy(), payload[nq + nv :] > 0.5)

    return decode


def world_state(world: World) -> NDArray[np.float64]:
    """The world's whole integration state (time, qpos, qvel, controls, applied forces, warm start)."""
    sig = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(world.model, sig))
    mujoco.mj_getState(world.model, world.data, state, sig)
    return state


def restore_sim_backend(
    scene: SceneSpec, state: NDArray[np.float64], active: NDArray[np.bool_], servo_period_s: float
) -> tuple[MujocoBackend, World]:
    """The same world rebuilt in another process (the scene is deterministic for its seed) and put in
    the given state, with the particles not in ``active`` taken out: a backend for the servo process."""
    world = World(scene)
    if not active.all():
        world.remove_particles(~active)
    mujoco.mj_setState(world.model, world.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(world.model, world.data)
    return MujocoBackend(world, servo_period_s), world


def sim_backend_factory(world: World, servo_period_s: float) -> Callable[[], tuple[MujocoBackend, World]]:
    """A picklable factory of ``world``'s backend as it is now, for a spawned servo process."""
    return partial(restore_sim_backend, world.scene, world_state(world), world.active.copy(), servo_period_s)
