"""``imrl-profile``: the executor's latencies in real time, as distributions, against their floors.

imrl-profile [--backend sim|ur] [--host H] [--policy SPEC] [--food NAME|none] [--duration S]
             [--stress N] [--safety NAME|off] [--seed S] [--out DIR]

Runs sequential scoops on the wall clock (the servo loop in its own process) for S seconds, with
N CPU-burning processes beside it (``--stress``), then reports p50/p90/p99/p99.9/max of the servo
tick's compute, its lateness and missed deadlines, planning + certification per target, level IK,
rendering, policy act() and the reaction latency (an observation's time to the first servo setpoint
of the segment made from it); and times the bare library calls (Ruckig, one mink solve, fcl
collide/distance, mj_kinematics) in the same process as the floors. Writes ``profile.json``,
``profile.md``, ``latency.png`` and ``timeline.png`` to ``--out``. Exit 0, 1 if the run faulted,
2 for usage or config errors.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
from pathlib import Path
from typing import Any

import numpy as np

from imrl_ctrl.cli import output_folder
from imrl_ctrl.config import ConfigError, load_bowl, load_food, load_robot, load_rtde, load_run, load_safety_choice

SERVO_BUDGET_US = 100.0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imrl-profile", description=__doc__.split("\n\n")[0])
    p.add_argument("--backend", choices=["sim", "ur"], default="sim", help="sim (MuJoCo) or ur (RTDE)")
    p.add_argument("--host", help="the UR controller's address (--backend ur; default: the rtde config's)")
    p.add_argument("--rtde", default="default", help="RTDE config: a name in configs/rtde/ or a YAML path")
    p.add_argument("--policy", default="bundled", help="bundled, expert, or a policy folder")
    p.add_argument("--food", default="none", help="a food in configs/foods/, a YAML path, or none (no particles)")
    p.add_argument("--bowl", help="bowl name in configs/bowls/ or a YAML path")
    p.add_argument("--duration", type=float, default=30.0, help="seconds of real time to run [s]")
    p.add_argument("--stress", type=int, default=0, help="CPU-burning processes run beside it")
    p.add_argument("--safety", help="safety layer: a name in configs/safety/, a YAML path, or off")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default="default", help="run config: a name in configs/run/ or a YAML path")
    p.add_argument("--out", type=Path, help="output folder (default runs/profile-<time>)")
    return p


def _burn() -> None:  # pragma: no cover - runs in a stress process until killed
    x = 0
    while True:
        x = (x * 1103515245 + 12345) & 0xFFFFFFFF


def _bare(cfg: Any, robot: Any, world_bowl: Any, origin: Any, q_ref: np.ndarray) -> dict[str, Any]:
    """The library calls' own cost, in this process (a full layer is built for them even with --safety off)."""
    from imrl_ctrl.profile_report import percentiles
    from imrl_ctrl.safety_layer import build_pipeline
    from safety.collision import bare_query_seconds
    from safety.level_ik import bare_solve_seconds
    from safety.pipeline import SafetyPipeline
    from safety.timing import bare_calculate_seconds

    safety = "default" if load_safety_choice(cfg.safety) is None else cfg.safety
    ex = cfg.executor
    pipe = build_pipeline(safety, robot, world_bowl, origin, cfg.sim.table_height_m, 1 / ex.servo_hz, 1 / ex.policy_hz)
    if not isinstance(pipe, SafetyPipeline):
        raise TypeError("the bare calls need the full layer")
    bare = {
        "ruckig calculate + sample": bare_calculate_seconds(pipe.limits, pipe.dt),
        "mink solve_ik (one QP)": bare_solve_seconds(pipe.level_ik, q_ref),
        **bare_query_seconds(pipe.collision, q_ref),
    }
    return {k: percentiles(v, 1e6) for k, v in bare.items()}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.host is not None and args.backend != "ur":
        print("imrl-profile: error: --host only applies to --backend ur", file=sys.stderr)
        return 2
    if not args.duration > 0 or args.stress < 0:
        print("imrl-profile: error: --duration must be > 0 s and --stress >= 0", file=sys.stderr)
        return 2
    overrides: dict[str, Any] = {"policy": args.policy, "food": args.food, "realtime": True, "seed": args.seed}
    overrides["scoops"] = 1000  # as many as fit in the duration (the most a run config allows)
    for key, v in (("bowl", args.bowl), ("safety", args.safety)):
        if v is not None:
            overrides[key] = v
    try:
        cfg = load_run(args.config, overrides)
        bowl, food, robot = load_bowl(cfg.bowl), load_food(cfg.food), load_robot(cfg.robot)
        rtde = load_rtde(args.rtde)
        if args.host is not None:
            rtde = rtde.model_copy(update={"host": args.host})
        load_safety_choice(cfg.safety)
        from imrl_ctrl.policy_factory import make_policy

        policy, desc = make_policy(cfg.policy, cfg.executor.policy_hz, cfg.seed)
    except ConfigError as err:
        print(f"imrl-profile: error: {err}", file=sys.stderr)
        return 2
    out = output_folder("imrl-profile", args.out, "profile")
    if out is None:
        return 2
    return _run(args, cfg, bowl, food, robot, policy, desc, out, rtde)


def _run(args: Any, cfg: Any, bowl: Any, food: Any, robot: Any, policy: Any, desc: str, out: Path, rtde: Any) -> int:
    from tqdm import tqdm

    from imrl_ctrl.episode import run_scoops
    from imrl_ctrl.profile_report import markdown, percentiles, plot, slowest_plans, write_plans_csv
    from imrl_ctrl.telemetry import Telemetry

    print(f"imrl-profile: {args.duration:.0f} s real time, policy {desc}, food {food.name}, stress {args.stress}")
    ctx = mp.get_context("fork")
    burners = [ctx.Process(target=_burn, daemon=True) for _ in range(args.stress)]
    for b in burners:
        b.start()
    tel = Telemetry()
    holder: list[Any] = []
    bar = tqdm(total=round(args.duration), desc="profiling", unit="s", dynamic_ncols=True)

    def on_scoop(res: Any, sim_s: float) -> None:
        bar.n = min(round(sim_s), bar.total)
        bar.set_postfix_str(f"scoops {res.index + 1}")
        bar.refresh()

    def on_ur_scoop(i: int, wall_s: float) -> None:
        bar.n = min(round(wall_s), bar.total)
        bar.set_postfix_str(f"scoops {i + 1}")
        bar.refresh()

    try:
        if args.backend == "ur":
            from imrl_ctrl.backends.base import BackendError
            from imrl_ctrl.ur_session import run_ur_scoops

            try:
                ur = run_ur_scoops(
                    cfg, rtde, bowl, food, robot, policy, tel, max_wall_s=args.duration, on_scoop=on_ur_scoop,
                    on_executor=holder.append,
                )  # fmt: skip
            except BackendError as err:
                print(f"imrl-profile: error: {err}", file=sys.stderr)
                return 1
            fault, n_scoops, rtf = ur.fault, ur.scoops, float("nan")
        else:
            run = run_scoops(
                cfg, bowl, food, robot, policy, tel, frames=False, on_scoop=on_scoop, max_wall_s=args.duration,
                on_executor=holder.append,
            )  # fmt: skip
            fault, n_scoops = run.fault, len(run.scoops)
            rtf = float(run.loop.get("physics_realtime_factor", float("nan")))
    finally:
        for b in burners:
            b.kill()
        bar.close()
    ex = holder[0]
    servo = ex.servo_stats
    ticks = int(servo.get("ticks", tel.ticks))
    missed = int(servo.get("missed", 0))
    q = tel.column("q_setpoint")
    q_ref = q[len(q) // 2] if len(q) else np.zeros(6)
    print("timing the bare library calls ...", flush=True)
    from imrl_ctrl.sim.scene import SceneSpec, World

    world = World(SceneSpec(bowl, food, cfg.fill_fraction, cfg.seed, cfg.sim))
    bare = _bare(cfg, robot, world.bowl, world.bowl_origin_m, q_ref)
    series = {
        "servo_tick_us": (tel.column("dt_safety") + tel.column("dt_command")) * 1e6,
        "lateness_ms": tel.column("lateness") * 1e3,
        "physics_ms": tel.column("dt_physics") * 1e3,
        "certify_ms": np.array(ex.plan_s) * 1e3,
        "level_ik_ms": np.array(ex.level_ik_s) * 1e3,
        "render_ms": np.array(ex.render_s) * 1e3,
        "act_ms": np.array(ex.inference_s) * 1e3,
        "reaction_ms": ex.reaction_s() * 1e3,
        "t_s": tel.column("t_scheduled"),
    }
    rep = ex.servo_report
    fifo = "SCHED_FIFO" if rep.get("sched_fifo") else f"no SCHED_FIFO ({rep.get('sched_fifo_error', 'not asked')})"
    aff = f"CPU {rep['affinity']}" if rep.get("affinity") else "no affinity"
    profile: dict[str, Any] = {
        "backend": args.backend,
        "policy": desc,
        "food": food.name,
        "safety": cfg.safety,
        "stress": args.stress,
        "duration_s": float(servo.get("wall_s", args.duration)),
        "ticks": ticks,
        "missed_deadlines": missed,
        "missed_deadline_fraction": missed / max(1, ticks + missed),
        "late_ticks": int(servo.get("late_ticks", 0)),
        "fault": fault,
        "scoops": n_scoops,
        "physics_realtime_factor": rtf,
        "refused_segments": int(servo.get("refused_segments", 0)),
        "switch_lead_max_s": ex.switch_lead_max_s,
        "servo_process": rep,
        "servo_process_summary": f"{fifo}, {aff}, gc {rep.get('gc', '?')}",
        "warm_up_s": ex.warm_up_s,
        **{k: percentiles(v) for k, v in series.items() if k != "t_s"},
        "bare_us": bare,
        "slowest_plans": slowest_plans(ex.plan_log),
    }
    st = profile["servo_tick_us"]["p50"]
    profile["ratios"] = {
        "ruckig calculate + sample": st / bare["ruckig calculate + sample"]["p50"],
        "fcl_collide": profile["certify_ms"]["p50"] * 1e3 / bare["fcl_collide"]["p50"],
        "mink solve_ik (one QP)": profile["level_ik_ms"]["p50"] * 1e3 / bare["mink solve_ik (one QP)"]["p50"],
    }
    profile["ratio_meaning"] = {
        "ruckig calculate + sample": "servo tick compute / one bare Ruckig calculation (what the old tick ran)",
        "fcl_collide": "plan + certify per target / one bare fcl collide",
        "mink solve_ik (one QP)": "level IK per target / one mink QP",
    }
    (out / "profile.json").write_text(json.dumps(profile, indent=2, default=float))
    tel.save(out)  # telemetry.npz (one row per servo tick) and events.jsonl, to dig into
    write_plans_csv(out / "plans.csv", ex.plan_log)
    table = markdown(profile)
    (out / "profile.md").write_text("# imrl-profile\n\n" + table)
    plans = np.array([(r.t, r.wall_s, 1.0 if r.outcome in ("accepted", "modified") else 0.0) for r in ex.plan_log])
    pngs = plot(profile, series, plans.reshape(-1, 3), out)
    print(table)
    names = ", ".join(p.name for p in pngs)
    print(f"wrote {out}/profile.json, profile.md, plans.csv, telemetry.npz, events.jsonl, {names}")
    if fault:
        print(f"imrl-profile: the run FAULTED: {fault}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
