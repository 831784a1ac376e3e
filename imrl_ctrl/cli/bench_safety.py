"""``imrl-bench-safety``: the cost of the safety pipeline by stage, against the bare library calls
measured in the same process.

Runs the expert through the full layer on the sim backend on simulated time (physics time is not
counted: only the pipeline's own stages): ``total`` is the servo tick (sampling the committed
segment); validation, level IK, Ruckig over the horizon and certification run once per planned
target ("when they run"). Then times bare Ruckig, mink, fcl and MuJoCo-kinematics calls.
Prints a table and writes ``bench_safety.json`` and ``bench_safety.png`` to ``--out``.

    imrl-bench-safety [--food cereal] [--scoops 2] [--out DIR]
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.config import ConfigError, load_bowl, load_food, load_robot, load_run
from imrl_ctrl.episode import run_scoops
from imrl_ctrl.sim.expert import ScriptedExpert
from imrl_ctrl.sim.metrics import ScoopResult
from imrl_ctrl.telemetry import Telemetry
from safety.collision import bare_query_seconds
from safety.level_ik import bare_solve_seconds
from safety.pipeline import SafetyPipeline
from safety.timing import bare_calculate_seconds

#: telemetry column of each stage; "total" is the whole pipeline in the tick
STAGE_COLUMNS = {
    "validate": "dt_validate",
    "level_ik": "dt_level_ik",
    "timing (Ruckig)": "dt_timing",
    "certification": "dt_certify",
    "total": "dt_safety",
}
BUDGET_S = 1e-3  # the goal: the whole pipeline under 1 ms at p99 of a 2 ms tick


def _stats(x_s: NDArray[np.float64]) -> dict[str, float]:
    us = np.asarray(x_s) * 1e6
    if us.size == 0:
        return {"n": 0, "p50_us": 0.0, "p99_us": 0.0, "max_us": 0.0, "mean_us": 0.0}
    return {
        "n": int(us.size),
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
        "mean_us": float(us.mean()),
    }


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imrl-bench-safety", description=__doc__.split("\n\n")[0])
    p.add_argument("--food", default="cereal", help="food name in configs/foods/ or a YAML path")
    p.add_argument("--scoops", type=int, default=2, help="expert scoops to time (each ~5 s of sim)")
    p.add_argument("--out", type=Path, help="output folder (default runs/bench-safety-<time>)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = load_run(overrides={"food": args.food, "scoops": args.scoops, "safety": "default"})
        bowl, food, robot = load_bowl(cfg.bowl), load_food(cfg.food), load_robot(cfg.robot)
    except ConfigError as err:
        print(f"imrl-bench-safety: error: {err}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"bench-safety-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    out.mkdir(parents=True, exist_ok=True)
    tel = Telemetry()
    t0 = time.perf_counter()

    def progress(res: ScoopResult, sim_s: float) -> None:
        wall = time.perf_counter() - t0
        print(
            f"  scoop {res.index + 1}/{args.scoops}: {res.outcome}  ({sim_s:.1f} s sim, {wall:.0f} s wall)", flush=True
        )

    print(f"timing the safety pipeline on {args.scoops} expert scoop(s) of {args.food} ...", flush=True)
    pipes: list[SafetyPipeline] = []
    run = run_scoops(
        cfg,
        bowl,
        food,
        robot,
        ScriptedExpert(1.0 / cfg.executor.policy_hz, cfg.seed),
        tel,
        frames=False,
        on_scoop=progress,
        on_pipeline=pipes.append,
    )
    mode = tel.column("mode")
    stages = {name: _stats(tel.column(col)) for name, col in STAGE_COLUMNS.items()}
    ran = {
        "validate (ticks with a target)": _stats(tel.column("dt_validate")[tel.column("dt_validate") > 0]),
        "level_ik (ticks it ran)": _stats(tel.column("dt_level_ik")[tel.column("dt_level_ik") > 0]),
        "certification (ticks it ran)": _stats(tel.column("dt_certify")[tel.column("dt_certify") > 0]),
    }
    samples = tel.column("certify_samples")
    pipe = pipes[0]
    q_ref = tel.column("q_setpoint")[int(np.argmax(tel.column("loaded") > 0))]
    print("timing the bare library calls ...", flush=True)
    bare = {
        "ruckig calculate + sample": _stats(bare_calculate_seconds(pipe.limits, pipe.dt)),
        "mink solve_ik (one QP, daqp)": _stats(bare_solve_seconds(pipe.level_ik, q_ref)),
        **{k: _stats(v) for k, v in bare_query_seconds(pipe.collision, q_ref).items()},
    }
    total = tel.column("dt_safety")
    report: dict[str, Any] = {
        "food": args.food,
        "scoops": [r.outcome for r in run.scoops],
        "ticks": int(tel.ticks),
        "ticks_braking_or_holding": int(np.sum(mode > 0)),
        "stages_per_tick": stages,
        "stages_when_they_run": ran,
        "certification_checks_per_tick": {
            "p50": float(np.percentile(samples, 50)),
            "p99": float(np.percentile(samples, 99)),
            "max": float(samples.max()),
        },
        "bare_calls": bare,
        "ratios": {
            "timing p50 / ruckig p50": stages["timing (Ruckig)"]["p50_us"]
            / bare["ruckig calculate + sample"]["p50_us"],
            "level_ik p50 (when run) / mink solve p50": ran["level_ik (ticks it ran)"]["p50_us"]
            / bare["mink solve_ik (one QP, daqp)"]["p50_us"],
            "certification p50 (when run) / fcl collide p50": ran["certification (ticks it ran)"]["p50_us"]
            / bare["fcl_collide"]["p50_us"],
        },
        "budget_us": BUDGET_S * 1e6,
        "fraction_of_ticks_over_budget": float(np.mean(total > BUDGET_S)),
        "interventions": dict(pipe.interventions),
    }
    _print(report)
    (out / "bench_safety.json").write_text(json.dumps(report, indent=2))
    _plot(out / "bench_safety.png", tel, report)
    print(f"wrote {out / 'bench_safety.json'} and {out / 'bench_safety.png'}")
    return 0


def _print(rep: dict[str, Any]) -> None:
    print(f"\nper servo tick over {rep['ticks']} ticks (scoops: {', '.join(rep['scoops'])}):")
    print(f"  {'stage':34s} {'p50 us':>9s} {'p99 us':>9s} {'max us':>9s}")
    for table in ("stages_per_tick", "stages_when_they_run", "bare_calls"):
        if table == "bare_calls":
            print("bare library calls (same process):")
        for name, s in rep[table].items():
            print(f"  {name:34s} {s['p50_us']:9.1f} {s['p99_us']:9.1f} {s['max_us']:9.1f}")
    c = rep["certification_checks_per_tick"]
    print(f"certification checks per tick: p50 {c['p50']:.0f}, p99 {c['p99']:.0f}, max {c['max']:.0f}")
    for k, v in rep["ratios"].items():
        print(f"  {k}: {v:.1f}x")
    print(f"ticks over the {rep['budget_us']:.0f} us budget: {100 * rep['fraction_of_ticks_over_budget']:.2f} %")


def _plot(path: Path, tel: Telemetry, rep: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for name, col in STAGE_COLUMNS.items():
        x = np.sort(tel.column(col) * 1e6)
        ax1.plot(x, np.linspace(0, 1, x.size), label=name)
    ax1.axvline(rep["budget_us"], color="k", ls="--", lw=1, label="1 ms budget")
    ax1.set_xscale("symlog", linthresh=10)
    ax1.set_xlim(left=0.0)
    ax1.set_xlabel("time per servo tick [us]")
    ax1.set_ylabel("fraction of ticks")
    ax1.set_title("safety pipeline per tick, by stage (CDF)")
    ax1.legend(fontsize=8)
    names = list(rep["stages_per_tick"])
    p99 = [rep["stages_per_tick"][n]["p99_us"] for n in names]
    p50 = [rep["stages_per_tick"][n]["p50_us"] for n in names]
    y = np.arange(len(names))
    ax2.barh(y - 0.2, p50, 0.4, label="p50")
    ax2.barh(y + 0.2, p99, 0.4, label="p99")
    ax2.set_yticks(y, names)
    ax2.axvline(rep["budget_us"], color="k", ls="--", lw=1)
    ax2.set_xlabel("us")
    ax2.set_title("p50 / p99 per tick")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
