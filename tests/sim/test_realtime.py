"""Realtime runs: the servo loop in its own (spawned) process, the policy side here, on the wall clock.

These tests assert what must hold whatever the machine's load: a run completes and moves the arm
along its committed segments; a dead servo process faults the executor; a hung policy side is
stopped by the servo's own watchdog; a dead policy side makes the servo process stop and exit.
They never assert a latency (``imrl-profile`` measures those).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from imrl_ctrl.backends.mujoco import MujocoBackend, SimObserver, sim_backend_factory, snapshot_decoder, snapshot_size
from imrl_ctrl.cli.run import main
from imrl_ctrl.config import load_bowl, load_food, load_robot, load_run
from imrl_ctrl.episode import home_q
from imrl_ctrl.executor import State
from imrl_ctrl.realtime import RealtimeExecutor
from imrl_ctrl.safety_layer import build_pipeline
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.telemetry import Telemetry
from imrl_ctrl.types import JointTarget, Observation

pytestmark = pytest.mark.sim


class Sway:
    """Targets a small sway of the base joint around the start pose; ``hang_at`` > 0: on that call
    it blocks for ``hang_s`` (a hung policy process)."""

    name = "sway"
    needs_frames = False

    def __init__(self, q0: np.ndarray, hang_at: int = 0, hang_s: float = 0.0) -> None:
        self.q0, self.hang_at, self.hang_s, self.calls = q0, hang_at, hang_s, 0

    def reset(self, *, seed: int | None = None) -> None:
        del seed

    def act(self, obs: Observation) -> JointTarget:
        self.calls += 1
        if self.calls == self.hang_at:
            time.sleep(self.hang_s)
        q = self.q0.copy()
        q[0] += 0.15 * np.sin(0.5 * obs.t)
        return JointTarget(t_obs=obs.t, q=q)


def _executor(hang_at: int = 0, hang_s: float = 0.0) -> tuple[RealtimeExecutor, World]:
    cfg = load_run("default", {"food": "none", "realtime": True})
    robot = load_robot(cfg.robot)
    world = World(SceneSpec(load_bowl(cfg.bowl), load_food("none"), 0.5, 0, cfg.sim))
    home = home_q(world, robot)
    world.robot.teleport(world.data, home)
    dt = 1.0 / cfg.executor.servo_hz
    pipe = build_pipeline("default", robot, world.bowl, world.bowl_origin_m, 0.0, dt, 1.0 / cfg.executor.policy_hz)
    ex = RealtimeExecutor(
        MujocoBackend(world, dt),
        sim_backend_factory(world, dt),
        world,
        Sway(home, hang_at, hang_s),
        SimObserver(world),
        pipe,
        cfg.executor,
        Telemetry(),
        snapshot_decoder(world),
        snapshot_size=snapshot_size(world),
        max_duration_s=30.0,
    )
    return ex, world


def test_realtime_run_with_no_food_completes_a_scoop_motion(tmp_path: Path) -> None:
    """imrl-run --realtime --food none with the bundled policy: STOPPED, the scoop ran to its end,
    the servo process followed many committed segments, and the measured arm moved with them."""
    out = tmp_path / "rt"
    rc = main(["--backend", "sim", "--realtime", "--food", "none", "--scoops", "1", "--no-images", "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert rc == 0 and summary["executor_state"] == "STOPPED", summary["fault"]
    assert summary["scoops"][0]["completed"]
    loop = summary["loop"]
    assert loop["servo_process"]["gc"] == "frozen and disabled"
    assert loop["physics_realtime_factor"] > 1.0  # no food: the physics keeps up
    tel = np.load(out / "telemetry.npz")
    assert len(np.unique(tel["segment"])) > 20  # a segment per target, ~10 per second
    qm, qs = tel["q_measured"], tel["q_setpoint"]
    assert np.ptp(qm, axis=0).max() > 0.2  # the arm moved
    assert np.abs(qm - qs).max() < 0.05  # and followed the setpoints it was sent


def test_servo_process_death_faults_the_executor() -> None:
    ex, _ = _executor()
    ex.start()
    assert ex.state is State.RUNNING, ex.fault
    assert ex.run_until(lambda _t: False, 0.5).reason == "timeout"
    os.kill(ex._proc.pid, signal.SIGKILL)
    res = ex.run_until(lambda _t: False, 2.0)
    ex.stop()
    assert res.reason == "fault" and ex.state is State.FAULTED
    assert "servo process died" in (ex.fault or ""), ex.fault


def test_hung_policy_is_stopped_by_the_servo_watchdog() -> None:
    """act() blocks for 1.6 s on its 8th call: the servo process, seeing no heartbeat for stop_after_s,
    stops the robot by itself; when the policy side wakes it reads the fault and goes FAULTED."""
    ex, _ = _executor(hang_at=8, hang_s=1.6)
    ex.start()
    res = ex.run_until(lambda _t: False, 4.0)
    ex.stop()
    assert res.reason == "fault" and ex.state is State.FAULTED
    assert "policy process has been silent" in (ex.fault or ""), ex.fault
    assert ex.servo_stats["policy_silent"] == 1
    dq = np.abs(ex.telemetry.column("dq_measured")).max(axis=1)
    assert dq[:-200].max() > 0.02  # it was swaying
    assert dq[-200:].max() < 0.005  # and has been at rest for the last 0.4 s


def _start_and_die(conn: Any) -> None:  # runs in a helper process: the policy side that dies
    ex, _ = _executor()
    ex.start()
    ex.run_until(lambda _t: False, 0.3)
    conn.send(ex._proc.pid)
    os._exit(0)  # no cleanup: as if killed


def _running(pid: int) -> bool:
    """The process exists and is not a zombie (an orphan's exit may wait for a reaper)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state not in ("Z", "X")


def test_dead_policy_process_makes_the_servo_stop_and_exit() -> None:
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    helper = ctx.Process(target=_start_and_die, args=(child,))
    helper.start()
    assert parent.poll(60.0), "the helper never started a servo process"
    pid = parent.recv()
    helper.join(10.0)
    deadline = time.monotonic() + 5.0
    alive = True
    while alive and time.monotonic() < deadline:
        alive = _running(pid)
        time.sleep(0.05)
    if alive:
        os.kill(pid, signal.SIGKILL)
    assert not alive, "the servo process outlived its policy process"


def test_imrl_profile_writes_its_distributions_and_plots(tmp_path: Path) -> None:
    from imrl_ctrl.cli.profile import main as profile_main

    assert profile_main(["--host", "127.0.0.1"]) == 2  # --host belongs to --backend ur: a usage error
    out = tmp_path / "prof"
    assert profile_main(["--food", "none", "--duration", "3", "--out", str(out)]) == 0
    prof = json.loads((out / "profile.json").read_text())
    for key in ("servo_tick_us", "lateness_ms", "certify_ms", "reaction_ms", "act_ms"):
        s = prof[key]
        assert s["n"] > 0 and s["p50"] <= s["p99"] <= s["p999"] <= s["max"], (key, s)
    # the servo loop ran at its rate for the time it ran (the run's warm-up, the servo process's start
    # and the policy's first step, comes out of the 3 s; on a slow day it was 1.2 s)
    from imrl_ctrl.config import load_run

    hz = load_run().executor.servo_hz
    assert prof["duration_s"] > 1.0 and prof["ticks"] >= 0.9 * hz * prof["duration_s"], prof
    assert prof["backend"] == "sim" and prof["stress"] == 0
    assert 0.0 <= prof["missed_deadline_fraction"] < 1.0 and prof["safety"] == "default"
    assert {"ruckig calculate + sample", "fcl_collide", "mj_kinematics"} <= set(prof["bare_us"])
    assert "| servo tick lateness |" in (out / "profile.md").read_text()
    import csv

    with (out / "plans.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == prof["certify_ms"]["n"]  # one row per plan, its stages within its wall time
    assert all(float(r["certify_ms"]) + float(r["timing_ms"]) <= float(r["plan_ms"]) + 1e-3 for r in rows)
    assert any(int(r["samples"]) > 0 for r in rows) and {r["outcome"] for r in rows} <= {
        "accepted", "modified", "rejected", ""}  # fmt: skip
    parts = ("path_checks", "stop_checks", "fine_checks")  # where certification's checks went: they add up
    assert all(int(r["samples"]) == sum(int(r[k]) for k in parts) for r in rows)
    assert any(int(r["stop_checks"]) > 0 for r in rows)  # (the path's boxes mostly lie in boxes the stops certified)
    sp = prof["slowest_plans"]
    assert sp["all"]["plans"] == len(rows) and sp["slowest"]["plan_ms"] >= sp["all"]["plan_ms"]
    assert "| the slowest (>= p99" in (out / "profile.md").read_text()
    for png in ("latency.png", "timeline.png"):
        assert (out / png).stat().st_size > 10_000
