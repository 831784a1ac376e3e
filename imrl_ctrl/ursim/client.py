"""Starting an ``imrl-ursim`` and talking to its control socket (tests, tools, the safety check)."""

from __future__ import annotations

import itertools
import json
import os
import socket
import subprocess
import sys
import time
from typing import Any

from imrl_ctrl.sim.metrics import ScoopResult
from imrl_ctrl.ursim.server import CONTROL_PORT

_served = itertools.count()


def loopback_address() -> str:
    """A loopback address (127.P.H.L, P from the pid) that no other emulator of this process, nor
    of another process running at the same time, listens on: each its own ports."""
    n = next(_served)
    return f"127.{os.getpid() % 250 + 1}.{n // 250}.{n % 250 + 1}"


class UrsimControl:
    """JSON lines to an emulator's control socket: ``call("state")``, ``call("stall", seconds=0.1)``."""

    def __init__(self, host: str, port: int = CONTROL_PORT, timeout_s: float = 5.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        self.f = self.sock.makefile("rwb")

    def call(self, cmd: str, **kw: Any) -> dict[str, Any]:
        self.f.write((json.dumps({"cmd": cmd, **kw}) + "\n").encode())
        self.f.flush()
        reply = json.loads(self.f.readline())
        if not reply.get("ok"):
            raise RuntimeError(f"imrl-ursim refused {cmd}: {reply.get('error')}")
        return dict(reply)

    def close(self) -> None:
        self.f.close()
        self.sock.close()

    def __enter__(self) -> UrsimControl:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Ursim:
    """An ``imrl-ursim`` process on ``bind`` (127.0.0.K), started and stopped by its owner."""

    def __init__(self, bind: str, *args: str, timeout_s: float = 30.0) -> None:
        self.bind = bind
        cmd = [sys.executable, "-m", "imrl_ctrl.cli.ursim", "--bind", bind, "--parent-pid", str(os.getpid()), *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + timeout_s
        assert self.proc.stdout is not None
        self.lines: list[str] = []
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line.rstrip())
            if "ready on" in line:
                return
        self.stop()
        raise RuntimeError(f"imrl-ursim on {bind} did not start: {' / '.join(self.lines)}")

    def control(self) -> UrsimControl:
        return UrsimControl(self.bind)

    def stop(self) -> str:
        """Terminate it; returns what it printed after starting."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                out, _ = self.proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                out, _ = self.proc.communicate()
        else:
            out = self.proc.stdout.read() if self.proc.stdout else ""
        return out or ""

    def __enter__(self) -> Ursim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class UrsimJudge:
    """The emulator's scoring of each scoop (``scoop_begin`` / ``scoop_end`` on its control socket):
    what its simulated food did, judged there with ``sim.metrics.ScoopJudge`` as in sim; the
    scooped particles are eaten there too. Needs an emulator started with ``--food``."""

    def __init__(self, host: str, port: int = CONTROL_PORT) -> None:
        self.ctl = UrsimControl(host, port)
        if not self.ctl.call("state").get("particles_active"):
            self.ctl.close()
            raise RuntimeError(f"the emulator at {host} has no food to score: start it with imrl-ursim --food NAME")

    def begin(self) -> None:
        self.ctl.call("scoop_begin")

    def end(self, index: int, *, completed: bool, policy_phase: str = "") -> ScoopResult:
        reply = self.ctl.call("scoop_end", index=index, completed=completed, phase=policy_phase)
        return ScoopResult(**reply["result"])

    def close(self) -> None:
        self.ctl.close()
