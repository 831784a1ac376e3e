"""The real ur_rtde 1.6.5 client against ``imrl-ursim`` (each test starts its own on its own
loopback address, and stops it), and the RTDE backend over it."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from imrl_ctrl.backends.base import BackendError
from imrl_ctrl.backends.rtde import RtdeBackend
from imrl_ctrl.config import RtdeConfig
from imrl_ctrl.types import Setpoint
from imrl_ctrl.ur_session import run_expert, run_expert_reporting_servo
from imrl_ctrl.ursim.client import Ursim, loopback_address

pytestmark = pytest.mark.sim
rtde_control = pytest.importorskip("rtde_control")
rtde_receive = pytest.importorskip("rtde_receive")
dashboard_client = pytest.importorskip("dashboard_client")

HOME = [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]


@pytest.fixture
def ursim() -> Iterator[Ursim]:
    with Ursim(loopback_address(), "--initial-q", *map(str, HOME)) as u:
        yield u


def _stream(c: object, q0: list[float], n: int, amp: float = 0.1) -> bool:
    ok = True
    for i in range(n):
        t0 = c.initPeriod()  # type: ignore[attr-defined]
        q = list(q0)
        q[0] += amp * i / n  # a ramp: ends amp away
        ok = c.servoJ(q, 0.0, 0.0, 0.002, 0.03, 2000) and ok  # type: ignore[attr-defined]
        c.waitPeriod(t0)  # type: ignore[attr-defined]
    return ok


def test_an_unmodified_receive_interface_and_dashboard_work(ursim: Ursim) -> None:
    """ur_rtde's RTDEReceiveInterface with its default variable list, and DashboardClient."""
    r = rtde_receive.RTDEReceiveInterface(ursim.bind)
    try:
        assert np.allclose(r.getActualQ(), HOME, atol=1e-3)
        assert r.getRobotMode() == 7 and r.getSafetyMode() == 1
        t1 = r.getTimestamp()
        time.sleep(0.1)
        assert r.getTimestamp() > t1, "the state streams"
    finally:
        r.disconnect()
    d = dashboard_client.DashboardClient(ursim.bind)
    d.connect()
    try:
        assert d.isConnected()
        assert "NORMAL" in d.safetystatus()
    finally:
        d.disconnect()


def test_connect_stream_servoj_stop_and_reconnect(ursim: Ursim) -> None:
    t0 = time.perf_counter()
    r = rtde_receive.RTDEReceiveInterface(ursim.bind)
    c = rtde_control.RTDEControlInterface(ursim.bind)
    connect_s = time.perf_counter() - t0
    try:
        assert connect_s < 1.0, f"connect and start took {connect_s:.2f} s"
        assert c.isProgramRunning()
        assert _stream(c, HOME, 250, amp=0.1)
        moved = r.getActualQ()[0] - HOME[0]
        assert 0.08 < moved < 0.11, moved
        assert c.servoStop(4.0)
        time.sleep(0.3)
        assert np.max(np.abs(r.getActualQd())) < 0.01, "servoStop brought the arm to rest"
        c.disconnect()
        assert not c.isConnected()
        c.reconnect()
        assert c.isConnected() and c.isProgramRunning()
        assert _stream(c, r.getActualQ(), 50, amp=0.02)
        c.servoStop(4.0)
    finally:
        c.disconnect()
        r.disconnect()


def test_protective_stop_refuses_servoj_until_recovered(ursim: Ursim) -> None:
    r = rtde_receive.RTDEReceiveInterface(ursim.bind)
    c = rtde_control.RTDEControlInterface(ursim.bind)
    d = dashboard_client.DashboardClient(ursim.bind)
    d.connect()
    try:
        with ursim.control() as ctl:
            ctl.call("protective_stop")
        time.sleep(0.05)
        assert r.isProtectiveStopped() and r.getSafetyMode() == 3
        assert not c.servoJ(HOME, 0.0, 0.0, 0.002, 0.03, 2000), "servoJ is refused in a protective stop"
        d.unlockProtectiveStop()
        c.reuploadScript()
        time.sleep(0.02)  # the receive interface's next packet
        assert r.getSafetyMode() == 1 and c.isProgramRunning()
        assert _stream(c, r.getActualQ(), 50, amp=0.02)
        c.servoStop(4.0)
    finally:
        d.disconnect()
        c.disconnect()
        r.disconnect()


def test_a_contact_with_the_table_is_a_protective_stop(ursim: Ursim) -> None:
    """Driving the spoon into the table (no safety layer here): the emulated robot stops itself and
    logs the contact."""
    r = rtde_receive.RTDEReceiveInterface(ursim.bind)
    c = rtde_control.RTDEControlInterface(ursim.bind)
    try:
        below = [1.043, -0.797, 1.715, 0.77, 1.059, -0.237]  # the spoon tip 3 cm under the table
        for i in range(1500):
            t0 = c.initPeriod()
            a = min(1.0, i / 600)
            q = [h + a * (b - h) for h, b in zip(HOME, below, strict=True)]
            if not c.servoJ(q, 0.0, 0.0, 0.002, 0.03, 2000):
                break
            c.waitPeriod(t0)
        deadline = time.monotonic() + 0.2  # the receive interface's own copy of the state lags a packet
        while not r.isProtectiveStopped() and time.monotonic() < deadline:
            time.sleep(0.005)
        assert r.isProtectiveStopped()
        with ursim.control() as ctl:
            st = ctl.call("state")
            forces = ctl.call("contacts")["max_force_n"]
        assert "contact" in st["stop_reason"]
        assert any(k.startswith("spoon") for k in forces), forces
    finally:
        c.disconnect()
        r.disconnect()


def test_the_backend_reads_commands_and_names_each_fault(ursim: Ursim) -> None:
    cfg = RtdeConfig(host=ursim.bind)
    far = np.array(HOME) + 0.3
    with pytest.raises(BackendError, match="from the start pose"):
        RtdeBackend(cfg, start_q=far).connect()
    b = RtdeBackend(cfg, start_q=np.array(HOME))
    with b:
        assert b.connect_s < 1.0
        st = b.read_state()
        assert np.allclose(st.q, HOME, atol=1e-3) and not st.protective_stop and st.fault is None
        z = np.zeros(6)
        for i in range(100):
            q = np.array(HOME)
            q[0] += 0.05 * i / 100
            b.command(Setpoint(i * 0.002, q, z, z))
            time.sleep(0.002)
        assert b.read_state().q[0] > HOME[0] + 0.01
        with ursim.control() as ctl:
            ctl.call("protective_stop")
        time.sleep(0.05)
        assert b.read_state().protective_stop
        with pytest.raises(BackendError, match=r"servoJ returned False .*protective stop"):
            b.command(Setpoint(1.0, np.array(HOME), z, z))
        b.stop("test")
        b.stop("again")  # idempotent
        assert b.stopped_reason == "test"
        b.recover_protective_stop()
        st = b.read_state()  # recovery returns once the receive interface shows the script playing
        assert st.fault is None and not st.protective_stop
        with ursim.control() as ctl:
            ctl.call("emergency_stop")
        time.sleep(0.05)
        with pytest.raises(BackendError, match=r"cannot recover: .*emergency stop"):
            b.recover_protective_stop()  # an e-stop is not unlocked on the dashboard
        with ursim.control() as ctl:
            ctl.call("drop_connection")
        time.sleep(0.1)
        with pytest.raises(BackendError, match="lost the connection"):
            b.read_state()


def test_the_robot_side_watchdog_stops_a_robot_whose_client_went_quiet(ursim: Ursim) -> None:
    """setWatchdog at connect: when our inputs stop (a hung or dead process), the robot ends its
    script and brakes by itself, and says so."""
    b = RtdeBackend(RtdeConfig(host=ursim.bind, watchdog_hz=50.0))
    b.connect()
    try:
        z = np.zeros(6)
        for i in range(100):
            q = np.array(HOME)
            q[0] += 0.002 * i
            b.command(Setpoint(i * 0.002, q, z, z))
            time.sleep(0.002)
        time.sleep(0.4)  # nothing sent for 20 watchdog periods
        st = b.read_state()
        assert st.fault is not None and "not running" in st.fault, st
        assert float(np.max(np.abs(st.dq))) < 0.01, "the robot is at rest"
        with ursim.control() as ctl:
            assert "watchdog" in ctl.call("state")["stop_reason"]
    finally:
        b.close()


def test_a_bad_address_is_a_clear_error() -> None:
    with pytest.raises(BackendError, match=r"cannot connect to the UR controller at 127\.0\.0\.254"):
        RtdeBackend(RtdeConfig(host="127.0.0.254")).connect()


# --- the executor over RTDE ----------------------------------------------------------------------
@pytest.fixture
def patient(tmp_path: Path) -> str:
    """The default safety config with the policy-silence stop at 3 s instead of 1 s and the tracking
    fault at 0.5 rad instead of 0.25, for the tests of the other paths over RTDE in real time. The
    scripted expert plans a scoop in its first act(): 0.17 s on a quiet machine, but 0.85-1.3 s
    measured beside the emulator with two CPU hogs on these 2 cores, so a loaded CI machine faulted
    the run on silence before the arm moved (2026-12-21); and the emulated arm, starved of CPU,
    lagged its setpoint past 0.25 rad before the injected stop came. The silence and tracking
    watchdogs have their own tests (tests/unit/test_watchdog.py, tests/safety)."""
    from imrl_ctrl.config import resolve_path

    data = yaml.safe_load(resolve_path("safety", "default").read_text())
    data["watchdog"]["stop_after_s"] = 3.0
    data["watchdog"]["tracking_fault_rad"] = 0.5
    path = tmp_path / "patient.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_imrl_profile_over_rtde(tmp_path: Path, patient: str) -> None:
    from imrl_ctrl.cli.profile import main as profile_main

    with Ursim(loopback_address()) as u:
        out = tmp_path / "prof"
        args = ["--backend", "ur", "--host", u.bind, "--policy", "expert", "--duration", "4", "--out", str(out),
                "--safety", patient]
        assert profile_main(args) == 0
    prof = json.loads((out / "profile.json").read_text())
    assert prof["backend"] == "ur" and prof["fault"] is None
    assert prof["ticks"] > 1000 and prof["certify_ms"]["n"] > 10


def _once_moving(u: Ursim, delay_s: float, act: Callable[[Any], None], seen: list[str]) -> threading.Thread:
    """A started thread that waits until the emulated arm moves (up to 30 s: a loaded machine
    starts the executor slowly), then ``delay_s``, then calls ``act(control)``. It gives up when
    the emulator is gone first, the error appended to ``seen`` (the test then says why)."""

    def run() -> None:
        try:
            with u.control() as ctl:
                for _ in range(600):
                    if max(abs(v) for v in ctl.call("state")["qd"]) > 0.05:
                        time.sleep(delay_s)
                        act(ctl)
                        return
                    time.sleep(0.05)
        except (OSError, ValueError) as err:
            seen.append(f"{type(err).__name__}: {err}")

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


def _ended(run: Any) -> str:
    return f"the run ended {run.executor_state} ({run.fault}) after {run.scoops} scoops"


def test_a_protective_stop_mid_scoop_faults_with_its_reason_and_keeps_the_record(patient: str) -> None:
    stopped: list[bool] = []
    seen: list[str] = []
    with Ursim(loopback_address()) as u:
        th = _once_moving(u, 1.0, lambda ctl: stopped.append(bool(ctl.call("protective_stop")["ok"])), seen)
        run, tel = run_expert(u.bind, 2, safety=patient)
        th.join(5.0)
    assert stopped, f"no stop injected ({seen}): {_ended(run)}"
    assert run.executor_state == "FAULTED" and "protective stop" in (run.fault or ""), run.fault
    assert tel.ticks > 500, "what was recorded before the stop is kept"
    assert any(e["kind"] == "fault" for e in tel.events)


def test_a_lost_connection_faults_the_executor_at_once(patient: str, capfd: pytest.CaptureFixture[str]) -> None:
    holder: list[Any] = []
    dropped: list[float] = []
    seen: list[str] = []
    with Ursim(loopback_address()) as u:

        def drop(ctl: Any) -> None:
            dropped.append(holder[0].clock.now())
            ctl.call("drop_connection")

        th = _once_moving(u, 0.5, drop, seen)
        run, tel = run_expert(u.bind, 3, holder.append, safety=patient)
        th.join(5.0)
    assert dropped, f"link not dropped ({seen}): {_ended(run)}"
    assert run.executor_state == "FAULTED" and "lost the connection" in (run.fault or ""), run.fault
    t_fault = next(e["t"] for e in tel.events if e["kind"] == "fault")
    late = t_fault - dropped[0]
    # FAULTED long before any silence watchdog could have said so (1 s); measured: imrl-bench-rtde.
    # Except where the servo tick's servoJ went out in the instant between the drop and the client
    # noticing it: ur_rtde's sendCommand then says "Lost connection to robot", reconnects inside
    # the call, and blocks until the emulator takes connections again (2 s after a drop). That
    # happened once in CI (2026-12-22: 2.5 s; it passed in 8 other runs that day). The
    # fault is the same; the robot-side watchdog stops the arm meanwhile.
    cap = capfd.readouterr()  # what ur_rtde's C++ side printed
    blocked = "Lost connection to robot" in cap.out + cap.err  # its sendCommand's catch: the send failed
    assert 0.0 <= late < (3.0 if blocked else 0.5), (late, blocked)


def test_a_killed_executor_leaves_the_robot_at_rest(patient: str) -> None:
    """Both our processes killed mid-scoop (nothing of ours can stop the arm): the robot-side
    watchdog ends the script and the robot brakes to rest by itself."""
    ctx = mp.get_context("spawn")
    with Ursim(loopback_address()) as u:
        parent, child = ctx.Pipe()
        helper = ctx.Process(target=run_expert_reporting_servo, args=(u.bind, child, patient))
        helper.start()
        assert parent.poll(60.0), "the executor never started its servo process"
        servo_pid = parent.recv()
        time.sleep(2.5)  # mid-scoop: kill it while the arm moves (not in a pause between motions,
        with u.control() as ctl:  # nor before the first: a loaded machine starts the executor slowly)
            for _ in range(300):
                before = ctl.call("state")
                moving = max(abs(v) for v in before["qd"])
                if moving > 0.05:
                    break
                time.sleep(0.05)
            os.kill(servo_pid, signal.SIGKILL)
            os.kill(helper.pid, signal.SIGKILL)
            t_kill = ctl.call("state")["t"]
            time.sleep(1.0)
            st = ctl.call("state")
            rows = ctl.call("telemetry", since=t_kill)["rows"]
        helper.join(5.0)
    assert moving > 0.01, f"the arm was moving when the processes died: {before}"
    assert st["runtime_state"] == 1 and "watchdog" in st["stop_reason"], st
    rest = next(r[0] for r in rows if max(abs(v) for v in r[2]) < 0.01) - t_kill
    assert rest < 1.0 / RtdeConfig().watchdog_hz + 0.5, f"at rest {rest:.3f} s after the kill"


@pytest.mark.parametrize("name", ["silence_long", "protective_stop_in_motion", "nan_target", "stale_targets"])
def test_scenarios_over_rtde_hold_every_invariant(name: str) -> None:
    """Project scenarios over RTDE (emulator per scenario, the oracle in it); the full list runs with
    ``imrl-safety-check tests/safety/scenarios --backend ur``."""
    from imrl_ctrl.scenario import load_scenario
    from imrl_ctrl.scenario.over_rtde import run_scenario_over_rtde

    path = Path(__file__).parents[1] / "safety" / "scenarios" / f"{name}.yaml"
    rep = run_scenario_over_rtde(load_scenario(path), str(path))
    assert rep.ok, rep.failures()
    assert rep.measured["steps"] > 100, "the emulator's oracle watched the run"
    assert any(i.source == "measured" for i in rep.invariants)


def test_imrl_run_over_rtde_and_its_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from imrl_ctrl.cli.run import main as run_main

    with Ursim(loopback_address(), "--initial-q", *map(str, np.array(HOME) + 0.2)) as u:
        base = ["--backend", "ur", "--host", u.bind, "--policy", "expert", "--scoops", "1"]
        # not at the start pose: refused, with the way out named
        assert run_main([*base, "--out", str(tmp_path / "a")]) == 1
        assert "--move-home" in capsys.readouterr().err
        rc = run_main([*base, "--move-home", "--out", str(tmp_path / "b")])
        out = tmp_path / "b" / "summary.json"
        summary = json.loads(out.read_text()) if out.exists() else {}
        assert rc == 0, (capsys.readouterr().err[-2000:], summary.get("fault"), summary.get("executor_state"))
        assert summary["scoops_run"] == 1 and summary["executor_state"] == "STOPPED"
    assert run_main(["--backend", "ur", "--scoops", "1"]) == 2  # the bundled policy needs frames
    assert "camera" in capsys.readouterr().err
    assert run_main(["--host", "127.0.0.1"]) == 2  # --host without --backend ur
