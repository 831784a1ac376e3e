"""The emulator's sockets and its 500 Hz tick.

- RTDE (30004): several clients at once (control, receive, IO), each with its own input-recipe
  counter from 1; one reply per setup request; data streamed to every started connection at its
  recipe's frequency (a decimation of the 500 Hz tick), inputs applied as they arrive.
- Dashboard (29999): one line per request, one line per reply.
- Script (30003): text accumulated up to the column-0 ``end``; then the script (re)starts.
- Control (``--control-port``, default 30020): JSON lines for tests and tools: fault injection
  (drop or delay RTDE packets, stall the tick, drop the connections, a protective stop at time t,
  freeze the script, e-stop, the speed slider), observability (state, telemetry, contacts, the
  oracle) and, with food, the scoring of each scoop (``scoop_begin``, ``scoop_end``).
- Frames (``--camera-port``, default 30040): the wrist and environment cameras (``frames.py``).

Everything binds to one loopback address (``--bind 127.0.0.K``) so several emulators run at once.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imrl_ctrl.clock import MonotonicClock
from imrl_ctrl.config import MetricsConfig
from imrl_ctrl.sim.metrics import ScoopJudge
from imrl_ctrl.ursim import codec
from imrl_ctrl.ursim.controller import Controller
from imrl_ctrl.ursim.frames import FrameServer

RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT, CONTROL_PORT = 30004, 29999, 30003, 30020
#: what the emulator reports as its software version (e-Series 5.15)
VERSION = (5, 15, 0, 0)
SERIAL = "20235500001"


@dataclass
class Faults:
    """Injected faults, set from the control socket."""

    drop_fraction: float = 0.0  # of outgoing RTDE data packets
    delay_s: float = 0.0  # added before each outgoing RTDE data packet
    stall_until: float = 0.0  # the tick stops until this monotonic time [s]
    offline_until: float = 0.0  # connections are refused until this monotonic time [s]
    rng: random.Random = field(default_factory=lambda: random.Random(0))


class RtdeConnection:
    """One RTDE client connection: its recipes and whether it streams."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.output: codec.Recipe | None = None
        #: the registers its output recipe sends (the tick builds only those)
        self.registers: frozenset[str] = frozenset()
        self.every = 1
        self.inputs: dict[int, codec.Recipe] = {}
        self.next_input = 1
        self.started = False
        self.alive = True
        self.send_lock = threading.Lock()

    def send(self, kind: int, payload: bytes = b"") -> None:
        with self.send_lock:
            self.sock.sendall(codec.frame(kind, payload))

    def close(self) -> None:
        self.alive = False
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        self.sock.close()


class Emulator:
    """The controller behind its sockets; ``serve_forever`` runs the tick until ``shutdown``."""

    def __init__(
        self,
        controller: Controller,
        bind: str = "127.0.0.1",
        control_port: int = CONTROL_PORT,
        oracle: Any = None,
        bowl_name: str = "",
        camera_port: int | None = None,
        render_size: int = 128,
        metrics: MetricsConfig | None = None,
    ) -> None:
        """``oracle``: an ``Oracle`` watching the controller's world (its figures on ``oracle``).
        ``camera_port``: serve the scene's camera frames there (``ursim/frames.py``). ``metrics``:
        score scoops on the control socket (``scoop_begin`` / ``scoop_end``) when there is food."""
        self.ctl = controller
        self.oracle = oracle
        self.bowl_name = bowl_name
        self.bind = bind
        self.lock = threading.RLock()
        self.faults = Faults()
        self.conns: list[RtdeConnection] = []
        self.running = True
        self.ticks = 0
        self.late_ticks = 0
        self.wall_start = time.monotonic()
        self._listeners: list[socket.socket] = []
        self.sched: dict[str, Any] = {}
        self.control_port = control_port
        world = controller.world
        self.judge = ScoopJudge(world, metrics) if metrics is not None and world.particle_count else None
        self.frames = FrameServer(world, self.lock, lambda: controller.t, render_size)
        self.camera_port = camera_port
        handlers: list[tuple[int, Callable[[socket.socket], None]]] = [
            (RTDE_PORT, self._rtde_client),
            (DASHBOARD_PORT, self._dashboard_client),
            (SCRIPT_PORT, self._script_client),
            (control_port, self._control_client),
        ]
        if camera_port is not None:
            handlers.append((camera_port, self.frames.handle))
        for port, handler in handlers:
            self._listen(port, handler)

    # --- sockets -----------------------------------------------------------------------------------
    def _listen(self, port: int, handler: Callable[[socket.socket], None]) -> None:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            srv.bind((self.bind, port))
        except OSError as err:
            srv.close()
            raise OSError(f"imrl-ursim: cannot listen on {self.bind}:{port}: {err}") from None
        srv.listen(8)
        self._listeners.append(srv)

        def accept() -> None:
            while self.running:
                try:
                    sock, _ = srv.accept()
                except OSError:
                    return
                if time.monotonic() < self.faults.offline_until and port in (RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT):
                    sock.close()  # the network is down: no reconnect either
                    continue
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                threading.Thread(target=self._guard, args=(handler, sock), daemon=True).start()

        threading.Thread(target=accept, daemon=True).start()

    @staticmethod
    def _guard(handler: Callable[[socket.socket], None], sock: socket.socket) -> None:
        try:
            handler(sock)
        except (OSError, codec.ProtocolError, ValueError):
            pass
        finally:
            with contextlib.suppress(OSError):
                sock.close()

    def _rtde_client(self, sock: socket.socket) -> None:
        conn = RtdeConnection(sock)
        with self.lock:
            self.conns.append(conn)
        framer = codec.Framer()
        try:
            while self.running and conn.alive:
                data = sock.recv(65536)
                if not data:
                    return
                for kind, payload in framer.feed(data):
                    self._rtde_packet(conn, kind, payload)
        finally:
            conn.alive = False
            with self.lock:
                if conn in self.conns:
                    self.conns.remove(conn)

    def _rtde_packet(self, conn: RtdeConnection, kind: int, payload: bytes) -> None:
        if kind == codec.V_PROTOCOL:
            conn.send(codec.V_PROTOCOL, b"\x01")
        elif kind == codec.V_VERSION:
            conn.send(codec.V_VERSION, struct.pack(">IIII", *VERSION))
        elif kind == codec.SETUP_OUT:
            (freq,) = struct.unpack_from(">d", payload)
            names = codec.split_names(payload[8:].decode())
            conn.output = codec.Recipe.of(1, names)
            conn.registers = frozenset(n for n in names if "_register_" in n)
            conn.every = max(1, round(1.0 / (self.ctl.dt * max(freq, 1e-3))))
            conn.send(codec.SETUP_OUT, conn.output.reply())
        elif kind == codec.SETUP_IN:
            names = codec.split_names(payload.decode())
            rec = codec.Recipe.of(conn.next_input, names)
            conn.inputs[rec.rid] = rec
            conn.next_input += 1
            conn.send(codec.SETUP_IN, rec.reply())
        elif kind == codec.START:
            conn.started = conn.output is not None and conn.output.ok
            conn.send(codec.START, b"\x01" if conn.started else b"\x00")
        elif kind == codec.PAUSE:
            conn.started = False
            conn.send(codec.PAUSE, b"\x01")
        elif kind == codec.DATA:
            found = conn.inputs.get(payload[0]) if payload else None
            if found is None or not found.ok:
                return
            values = found.unpack(payload)
            with self.lock:
                self.ctl.apply_inputs(values)

    def _dashboard_client(self, sock: socket.socket) -> None:
        sock.sendall(b"Connected: Universal Robots Dashboard Server\n")
        buf = b""
        while self.running:
            data = sock.recv(4096)
            if not data:
                return
            buf += data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                sock.sendall((self._dashboard(line.decode().strip()) + "\n").encode())

    def _dashboard(self, cmd: str) -> str:
        c = cmd.lower()
        with self.lock:
            ctl = self.ctl
            if c == "polyscopeversion":
                return "URSoftware {}.{}.{}.{} (Dec 01 2026)".format(*VERSION)
            if c == "get serial number":
                return SERIAL
            if c == "is in remote control":
                return "true"
            if c == "stop":
                ctl.stop_script("dashboard stop")
                return "Stopped"
            if c == "play":
                if ctl.script_loaded and ctl.safety_mode == 1:
                    ctl.runtime_state = 2
                    return "Starting program"
                return "Failed to execute: play"
            if c == "pause":
                ctl.runtime_state = 4
                return "Pausing program"
            if c == "unlock protective stop":
                return "Protective stop releasing" if ctl.unlock_protective_stop() else "Cannot unlock protective stop"
            if c == "close safety popup":
                return "closing safety popup"
            if c == "robotmode":
                return "Robotmode: RUNNING"
            if c == "safetystatus" or c == "safetymode":
                names = {1: "NORMAL", 3: "PROTECTIVE_STOP", 7: "ROBOT_EMERGENCY_STOP"}
                return f"Safetystatus: {names.get(ctl.safety_mode, 'FAULT')}"
            if c == "programstate":
                return {2: "PLAYING rtde_control", 4: "PAUSED rtde_control"}.get(ctl.runtime_state, "STOPPED")
            if c in ("power on", "brake release"):
                return {"power on": "Powering on", "brake release": "Brake releasing"}[c]
        return f"could not understand: '{cmd}'"

    def _script_client(self, sock: socket.socket) -> None:
        buf = b""
        while self.running:
            data = sock.recv(65536)
            if not data:
                return
            buf += data
            if b"\nend\n" in buf:
                with self.lock:
                    self.ctl.start_script()
                buf = b""

    def _control_client(self, sock: socket.socket) -> None:
        f = sock.makefile("rwb")
        for raw in f:
            try:
                reply = self.control(json.loads(raw))
            except (ValueError, KeyError, TypeError, RuntimeError) as err:  # a bad request, or one out of order
                reply = {"ok": False, "error": str(err)}
            f.write((json.dumps(reply) + "\n").encode())
            f.flush()

    # --- the control socket ------------------------------------------------------------------------
    def control(self, req: dict[str, Any]) -> dict[str, Any]:
        """One control request (see the module docstring) -> its JSON reply."""
        cmd = req["cmd"]
        ctl, fl = self.ctl, self.faults
        with self.lock:
            if cmd == "state":
                return {
                    "ok": True,
                    "t": ctl.t,
                    "q": ctl.world.robot.q(ctl.world.data).tolist(),
                    "qd": ctl.world.robot.dq(ctl.world.data).tolist(),
                    "robot_mode": ctl.robot_mode,
                    "safety_mode": ctl.safety_mode,
                    "runtime_state": ctl.runtime_state,
                    "stop_reason": ctl.stop_reason,
                    "speed_scaling": ctl.speed_scaling,
                    "connections": len(self.conns),
                    "bowl": self.bowl_name,
                    "ticks": self.ticks,
                    "late_ticks": self.late_ticks,
                    "realtime_factor": ctl.t / max(time.monotonic() - self.wall_start, 1e-9),
                    "particles_active": int(ctl.world.active.sum()),
                    "frames_served": self.frames.served,
                    "render_s": self.frames.render_s,
                    "sched": self.sched,
                }
            if cmd == "telemetry":
                since = float(req.get("since", 0.0))
                rows = ctl.telemetry(since)
                return {"ok": True, "columns": ["t", "q", "qd", "q_cmd"], "rows": rows}
            if cmd == "contacts":
                return {"ok": True, "max_force_n": dict(ctl.max_force_n)}
            if cmd == "oracle":
                if self.oracle is None:
                    return {"ok": False, "error": "this emulator runs without an oracle (--no-oracle)"}
                from dataclasses import asdict

                summ = self.oracle.summary
                return {"ok": True, "figures": asdict(summ.figures()), "summary": summ.as_dict()}
            if cmd == "reset_oracle":
                if self.oracle is not None:
                    self.oracle.reset()
                return {"ok": True}
            if cmd in ("scoop_begin", "scoop_end"):
                if self.judge is None:
                    return {"ok": False, "error": "this emulator has no food to score (start it with --food NAME)"}
                if cmd == "scoop_begin":
                    self.judge.begin()
                    return {"ok": True, "t": ctl.t}
                done, phase = bool(req.get("completed", True)), str(req.get("phase", ""))
                res = self.judge.end(int(req["index"]), completed=done, policy_phase=phase)
                return {"ok": True, "result": res.as_dict(), "eaten": self.judge.eat()}
            if cmd == "protective_stop":
                at = req.get("at")
                if at is None:
                    ctl.protective_stop("protective stop on demand")
                else:
                    ctl.pstop_at = float(at)
                return {"ok": True}
            if cmd == "emergency_stop":
                ctl.emergency_stop()
                return {"ok": True}
            if cmd == "speed_slider":
                ctl.speed_scaling = min(1.0, max(0.0, float(req["fraction"])))
                return {"ok": True}
            if cmd == "freeze_script":
                ctl.script_frozen = bool(req.get("on", True))
                return {"ok": True}
            if cmd == "drop_packets":
                fl.drop_fraction = float(req["fraction"])
                return {"ok": True}
            if cmd == "delay_packets":
                fl.delay_s = float(req["seconds"])
                return {"ok": True}
            if cmd == "stall":
                fl.stall_until = time.monotonic() + float(req["seconds"])
                return {"ok": True}
            if cmd == "drop_connection":
                # a dropped link, not a blip: reconnects are refused for ``offline_s`` (default 2 s)
                fl.offline_until = time.monotonic() + float(req.get("offline_s", 2.0))
                n = len(self.conns)
                for c in list(self.conns):
                    c.close()
                return {"ok": True, "dropped": n}
            if cmd == "teleport":
                q = [float(x) for x in req["q"]]
                ctl.world.robot.teleport(ctl.world.data, np.array(q))
                ctl._halt()
                return {"ok": True}
        return {"ok": False, "error": f"unknown control command {cmd!r}"}

    # --- the tick ------------------------------------------------------------------------------------
    def serve_forever(self, duration_s: float | None = None, fifo_priority: int = 0) -> None:
        """Tick at the controller's rate (500 Hz) until ``shutdown`` (or ``duration_s``). What was built
        before is frozen out of the garbage collector's walks. ``fifo_priority``: the tick thread asks
        for SCHED_FIFO (a controller's tick is not preempted by rendering or by the client's work);
        what was granted is in ``self.sched``."""
        import gc

        from imrl_ctrl.servo_process import ask_fifo

        gc.collect()
        gc.freeze()
        self.sched = ask_fifo(fifo_priority)
        clock = MonotonicClock(spin_s=0.0003)
        dt = self.ctl.dt
        next_t = clock.now()
        end = None if duration_s is None else next_t + duration_s
        while self.running and (end is None or next_t < end):
            next_t += dt
            clock.sleep_until(next_t)
            now = clock.now()
            if now - next_t > dt:
                self.late_ticks += 1
                if now - next_t > 0.1:  # far behind (stalled): start again from now
                    next_t = now
            if time.monotonic() < self.faults.stall_until:
                continue
            with self.lock:
                self.ctl.tick()
                self.ticks += 1
                conns = [c for c in self.conns if c.started and c.output is not None]
                regs = frozenset().union(*(c.registers for c in conns))
                out = self.ctl.outputs(regs)
            self._stream(conns, out)

    def _stream(self, conns: list[RtdeConnection], out: dict[str, object]) -> None:
        fl = self.faults
        for c in conns:
            if self.ticks % c.every or c.output is None:
                continue
            if fl.drop_fraction and fl.rng.random() < fl.drop_fraction:
                continue
            if fl.delay_s:
                time.sleep(fl.delay_s)
            try:
                c.send(codec.DATA, c.output.pack(out))
            except OSError:
                c.alive = False

    def stop_with_parent(self, pid: int, every_s: float = 0.5) -> None:
        """Stop ticking once ``pid`` is no longer this process's parent (it died: an emulator a test
        started must not outlive it, ticking and holding its ports)."""

        def watch() -> None:
            while self.running:
                if os.getppid() != pid:
                    self.running = False
                    return
                time.sleep(every_s)

        threading.Thread(target=watch, name="parent-watch", daemon=True).start()

    def shutdown(self) -> None:
        self.running = False
        self.frames.close()
        for s in self._listeners:
            with contextlib.suppress(OSError):
                s.close()
        for c in list(self.conns):
            c.close()
