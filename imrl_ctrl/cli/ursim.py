"""``imrl-ursim [--bind 127.0.0.K] [--bowl NAME|PATH] [--food NAME] ...``: a MuJoCo-backed UR
controller emulator that the unmodified ur_rtde client talks to (see ``imrl_ctrl/ursim``).

It prints one line ``imrl-ursim: ready on ADDR (rtde 30004, dashboard 29999, script 30003,
control PORT, frames PORT); food NAME, N particles`` once it listens, and runs until SIGINT/SIGTERM
(or ``--duration``, or ``--parent-pid``'s exit). It serves the wrist and environment cameras on the
frames port (``ursim/frames.py``); with ``--food`` it simulates the food (settled as in imrl-run)
and scores each scoop on its control socket. At exit it prints its real-time factor, and says when
it ran below real time. Exit 2 for a bad option, a bad config, or an address it cannot listen on.
"""

from __future__ import annotations

import argparse
import ipaddress
import signal
import sys
import time
from types import FrameType

import numpy as np

from imrl_ctrl.config import ConfigError, load_bowl, load_food, load_robot, load_run
from imrl_ctrl.episode import home_q
from imrl_ctrl.sim.foods import SceneError
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.ursim.controller import Controller
from imrl_ctrl.ursim.frames import CAMERA_PORT
from imrl_ctrl.ursim.server import CONTROL_PORT, Emulator


def _loopback(text: str) -> str:
    try:
        addr = ipaddress.ip_address(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an IP address (use 127.0.0.K)") from None
    if not addr.is_loopback:
        raise argparse.ArgumentTypeError(f"{text} is not a loopback address: the emulator listens on 127.0.0.K only")
    return str(addr)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imrl-ursim", description="Emulate a UR e-Series controller for ur_rtde.")
    p.add_argument("--bind", type=_loopback, default="127.0.0.1", help="loopback address to listen on (127.0.0.K)")
    p.add_argument("--control-port", type=int, default=CONTROL_PORT, help="JSON-lines control socket (faults, logs)")
    p.add_argument("--bowl", default="white_circular", help="bowl config name or path")
    p.add_argument("--food", default="none", help="food config name or path (default: none, the arm only)")
    p.add_argument("--fill", type=float, help="bowl fill fraction with --food (default: the run config's)")
    p.add_argument(
        "--camera-port", type=int, default=CAMERA_PORT, help="serve the wrist and environment camera frames here"
    )
    p.add_argument("--initial-q", type=float, nargs=6, metavar="Q", help="start joints [rad] (default: home)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--protective-stop-at", type=float, metavar="T", help="inject a protective stop at T [s]")
    p.add_argument("--drop-packets", type=float, default=0.0, metavar="F", help="drop this fraction of RTDE packets")
    p.add_argument("--delay-packets", type=float, default=0.0, metavar="S", help="delay each RTDE packet by S [s]")
    p.add_argument(
        "--fifo-priority",
        type=int,
        default=0,
        metavar="N",
        help="SCHED_FIFO priority of the 500 Hz tick thread (default 0: none). With --food on a 2-core machine "
        "the tick saturates a core, and at FIFO it starves the emulator's own socket threads and the client",
    )
    p.add_argument(
        "--parent-pid",
        type=int,
        metavar="PID",
        help="stop when this process (the one that started the emulator: a test, a tool) is gone",
    )
    p.add_argument("--duration", type=float, help="stop after this long [s] (default: until a signal)")
    p.add_argument(
        "--no-oracle", action="store_true", help="do not run the safety suite's oracle on the emulated world"
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        rc = load_run()
        robot = load_robot(rc.robot)
        fill = rc.fill_fraction if args.fill is None else args.fill
        world = World(SceneSpec(load_bowl(args.bowl), load_food(args.food), fill, args.seed, rc.sim))
    except (ConfigError, SceneError) as err:
        print(f"imrl-ursim: {err}", file=sys.stderr)
        return 2
    q0 = np.array(args.initial_q) if args.initial_q else home_q(world, robot)
    world.robot.teleport(world.data, q0)
    if world.particle_count:  # the food settles before anyone connects, as in imrl-run --backend sim
        world.settle(rc.sim.settle_s)
    oracle = None
    if not args.no_oracle:
        from imrl_ctrl.config import SafetyConfig
        from imrl_ctrl.scenario.oracle import Oracle, OracleBounds

        oracle = Oracle(world, OracleBounds.from_configs(SafetyConfig()), trace=False)
    ctl = Controller(world, robot, dt=1.0 / rc.executor.servo_hz, on_physics=None if oracle is None else oracle.observe)
    if args.protective_stop_at is not None:
        ctl.pstop_at = args.protective_stop_at
    try:
        emu = Emulator(
            ctl, args.bind, args.control_port, oracle=oracle, bowl_name=args.bowl, camera_port=args.camera_port,
            render_size=rc.sim.render_size_px, metrics=rc.metrics,
        )  # fmt: skip
    except OSError as err:
        print(str(err), file=sys.stderr)
        return 2
    emu.faults.drop_fraction, emu.faults.delay_s = args.drop_packets, args.delay_packets

    def _stop(signum: int, frame: FrameType | None) -> None:
        del signum, frame
        emu.running = False

    if args.parent_pid is not None:
        emu.stop_with_parent(args.parent_pid)
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    print(
        f"imrl-ursim: ready on {args.bind} (rtde 30004, dashboard 29999, script 30003, control {args.control_port}, "
        f"frames {args.camera_port}); food {world.scene.food.name}, {world.particle_count} particles",
        flush=True,
    )
    try:
        emu.serve_forever(args.duration, fifo_priority=args.fifo_priority)
    finally:
        emu.shutdown()
    rtf = ctl.t / max(1e-9, time.monotonic() - emu.wall_start)
    tick = "SCHED_FIFO" if emu.sched.get("sched_fifo") else "not real-time"
    print(
        f"imrl-ursim: stopped after {ctl.t:.1f} s of robot time, real-time factor {rtf:.3f}"
        f"{' (below real time: the robot ran slow)' if rtf < 0.98 else ''}, {emu.late_ticks} late ticks, "
        f"{emu.frames.served} frames served, tick {tick}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
