"""``imrl-bench-rtde [--repeat N] [--out DIR]``: the RTDE path's numbers against ``imrl-ursim``
(started here on a loopback address of its own), each repeated N times:

- connect: ``RtdeBackend.connect`` (receive, control with the script upload, dashboard) [s];
- tracking: the robot-reported ``actual_q`` against the setpoints streamed, during expert scoops [rad];
- lost connection: the emulator drops every RTDE connection mid-scoop; the time until our executor
  is FAULTED [ms];
- killed executor: both our processes SIGKILLed mid-scoop; the time until the emulated robot is at
  rest (its watchdog stops the script, then it brakes) [ms].

Writes ``bench_rtde.json``; exit 0, 1 if a run did not end as it must.

``imrl-bench-rtde --policy-sur SEED ... [--scoops N] [--food NAME]`` instead compares the bundled policy over RTDE
(frames and food from the emulator) with ``--backend sim`` on those seeds (``bench_policy_rtde.py``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from imrl_ctrl.cli import output_folder


def stats(x: list[float]) -> dict[str, float]:
    a = np.asarray(x, dtype=np.float64)
    if not a.size:
        return {"n": 0}
    return {"n": int(a.size), "min": float(a.min()), "median": float(np.median(a)), "max": float(a.max())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="imrl-bench-rtde", description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=3, help="repetitions of each measurement")
    p.add_argument("--out", type=Path, help="output folder (default runs/bench-rtde-<time>)")
    p.add_argument(
        "--policy-sur", type=int, nargs="+", metavar="SEED", help="compare the bundled policy over RTDE with sim"
    )
    p.add_argument("--scoops", type=int, default=3, help="--policy-sur: scoops per seed (the Quickstart's 3)")
    p.add_argument("--food", help="--policy-sur: the food (default: the run config's, cereal)")
    args = p.parse_args(argv)
    if args.repeat < 1 or args.scoops < 1:
        print("imrl-bench-rtde: error: --repeat and --scoops must be >= 1", file=sys.stderr)
        return 2
    out = output_folder("imrl-bench-rtde", args.out, "bench-rtde")
    if out is None:
        return 2
    if args.policy_sur:
        from imrl_ctrl.cli.bench_policy_rtde import policy_sur

        return policy_sur(args.policy_sur, args.scoops, out, args.food)
    from imrl_ctrl.backends.rtde import RtdeBackend
    from imrl_ctrl.config import RtdeConfig
    from imrl_ctrl.ur_session import run_expert, run_expert_reporting_servo
    from imrl_ctrl.ursim.client import Ursim, loopback_address

    host = loopback_address()
    res: dict[str, Any] = {"host": host, "repeat": args.repeat}
    bad: list[str] = []
    with Ursim(host) as u:
        connect = []
        for _ in range(args.repeat):
            b = RtdeBackend(RtdeConfig(host=host))
            b.connect()
            connect.append(b.connect_s)
            b.close()
        res["connect_s"] = stats(connect)
        print(f"connect: {res['connect_s']}", flush=True)
        lost, track_max, track_p99 = [], [], []
        for _ in range(args.repeat):
            holder: list[Any] = []
            dropped: list[float] = []

            def drop(holder: list[Any] = holder, dropped: list[float] = dropped) -> None:
                time.sleep(3.0)
                with u.control() as ctl:
                    dropped.append(holder[0].clock.now())
                    ctl.call("drop_connection", offline_s=0.5)

            th = threading.Thread(target=drop, daemon=True)
            th.start()
            run, tel = run_expert(host, 3, holder.append, move_home=True)  # from where the last one stopped
            th.join()
            time.sleep(0.6)  # the link is back
            if run.executor_state != "FAULTED" or "lost the connection" not in (run.fault or ""):
                bad.append(f"lost connection: ended {run.executor_state} ({run.fault})")
                continue
            t_fault = next(e["t"] for e in tel.events if e["kind"] == "fault")
            lost.append((t_fault - dropped[0]) * 1e3)
            print(f"  lost connection: {lost[-1]:.1f} ms, {run.fault}", flush=True)
            err = np.abs(tel.column("q_measured") - tel.column("q_setpoint")).max(axis=1)
            moving = err[200:-50] if len(err) > 300 else err
            track_max.append(float(moving.max()))
            track_p99.append(float(np.percentile(moving, 99)))
        res["lost_connection_to_faulted_ms"] = stats(lost)
        res["tracking_error_rad"] = {"max": stats(track_max), "p99": stats(track_p99)}
        print(f"lost connection -> FAULTED [ms]: {res['lost_connection_to_faulted_ms']}", flush=True)
        print(f"tracking |actual_q - setpoint| [rad]: {res['tracking_error_rad']}", flush=True)
        rest = []
        ctx = mp.get_context("spawn")
        for _ in range(args.repeat):
            parent, child = ctx.Pipe()
            helper = ctx.Process(target=run_expert_reporting_servo, args=(host, child))
            helper.start()
            if not parent.poll(60.0):
                bad.append("killed executor: it never started")
                helper.kill()
                continue
            servo_pid = parent.recv()
            time.sleep(2.5)
            with u.control() as ctl:
                for _ in range(20):  # kill it while the arm moves
                    if max(abs(v) for v in ctl.call("state")["qd"]) > 0.05:
                        break
                    time.sleep(0.05)
                try:
                    os.kill(servo_pid, signal.SIGKILL)
                    os.kill(helper.pid or 0, signal.SIGKILL)
                except ProcessLookupError:
                    bad.append("killed executor: it had already ended before the kill")
                    continue
                t_kill = ctl.call("state")["t"]
                time.sleep(1.5)
                rows = ctl.call("telemetry", since=t_kill)["rows"]
                st = ctl.call("state")
                u_ok = "watchdog" in st["stop_reason"]
            helper.join(5.0)
            at_rest = next((r[0] - t_kill for r in rows if max(abs(v) for v in r[2]) < 0.01), None)
            if at_rest is None or not u_ok:
                bad.append(f"killed executor: at rest {at_rest}, stop reason {st['stop_reason']!r}")
                continue
            if at_rest == 0.0:
                res["killed_while_at_rest"] = res.get("killed_while_at_rest", 0) + 1  # between moves: no sample
                continue
            rest.append(at_rest * 1e3)
        res["killed_executor_to_rest_ms"] = stats(rest)
        res["watchdog_period_ms"] = 1e3 / RtdeConfig().watchdog_hz
        print(f"killed executor -> robot at rest [ms]: {res['killed_executor_to_rest_ms']}", flush=True)
    res["failures"] = bad
    (out / "bench_rtde.json").write_text(json.dumps(res, indent=2))
    print(f"wrote {out}/bench_rtde.json")
    for why in bad:
        print(f"imrl-bench-rtde: {why}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
