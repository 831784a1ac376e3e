"""``imrl-record``: record demonstrations through the executor into an HDF5 file (robomimic layout).

imrl-record [--config NAME|PATH] [--out PATH] [--policy expert_anchored|expert] [--overwrite] [--smoke]
            [--engine local|ray] [--ray-address ADDR] [--workers N]

Each demo is one scoop, run through the full executor and safety layer on simulated time
(deterministic for its seed): ``scoops_per_bowl`` sequential scoops from each fresh bowl, each its
own demo. Bowls run in this process, or in parallel (``--workers`` local processes, or one Ray task
each with ``--engine ray``); the driver writes each finished bowl's demos to the file at once, in
order (a bowl that finishes early waits for those before it), so the file is the same whatever the
engine. The layout is documented in ``policies/demos.py``
and the README. Exit 0 when every demo ran, 1 if the executor faulted in any (those demos are
still recorded, with their outcome), 2 for usage/config errors, 130 on Ctrl-C (finished demos kept).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from imrl_ctrl.cli.run import UsageError
from imrl_ctrl.config import (
    BowlConfig,
    ConfigError,
    FoodConfig,
    RecordConfig,
    RobotConfig,
    RunConfig,
    load_bowl,
    load_food,
    load_record,
    load_robot,
    load_run,
    safety_json,
)
from imrl_ctrl.engine import EngineError, OrderedSink, add_engine_args, engine_from_args, init_worker, run_tasks
from imrl_ctrl.policy_factory import make_policy
from imrl_ctrl.recording import DemoSteps, DemoWriter, RecordingError, RecordingPolicy, env_args
from imrl_ctrl.sim.foods import SceneError
from imrl_ctrl.sim.metrics import ScoopResult

SMOKE: dict[str, Any] = {"demos_per_food": 1, "scoops_per_bowl": 1, "render_size_px": 64}
SMOKE_OUT = Path("data/demos-smoke.hdf5")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imrl-record", description="Record scooping demonstrations to HDF5.")
    p.add_argument("--config", default="default", help="record config: a name in configs/record/ or a YAML path")
    p.add_argument("--out", type=Path, help="output HDF5 file (default: the config's out, data/demos.hdf5)")
    p.add_argument("--policy", help="the demonstrating policy (default: the config's, 'expert_anchored')")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument(
        "--smoke", action="store_true", help=f"1 demo per food at 64 px, to {SMOKE_OUT} unless --out (for tests)"
    )
    add_engine_args(p, "demos")
    return p


@dataclass(frozen=True)
class DemoPlan:
    """What demo ``index`` runs: demo ``demo_index`` of ``foods[food_index]``, its seed and fill."""

    index: int
    food: str
    food_index: int
    demo_index: int
    seed: int
    fill_fraction: float


def plan_demos(cfg: RecordConfig) -> list[DemoPlan]:
    """Every demo of the set, interleaved by food (demo N: i = N // len(foods), j = N % len(foods))."""
    plans: list[DemoPlan] = []
    for i in range(cfg.demos_per_food):
        for j, food in enumerate(cfg.foods):
            seed = cfg.demo_seed(j, i)
            plans.append(DemoPlan(len(plans), food, j, i, seed, cfg.demo_fill(seed)))
    return plans


def resolve(args: argparse.Namespace) -> RecordConfig:
    cfg = load_record(args.config)
    overrides: dict[str, Any] = {**SMOKE} if args.smoke else {}
    if args.policy is not None:
        overrides["policy"] = args.policy
    if args.out is not None:
        overrides["out"] = args.out
    elif args.smoke:
        overrides["out"] = SMOKE_OUT
    if overrides:
        cfg = RecordConfig.model_validate({**cfg.model_dump(), **overrides})
    return cfg


def demo_run_config(base: RunConfig, p: DemoPlan) -> RunConfig:
    """The run config of one demo: ``base`` (one scoop, simulated time, the record's render size)
    with the demo's food, fill fraction and seed."""
    return RunConfig.model_validate(
        {**base.model_dump(), "food": p.food, "fill_fraction": p.fill_fraction, "seed": p.seed}
    )


@dataclass(frozen=True)
class DemoJob:
    """What a worker needs to record one demo: everything resolved in the main process."""

    plan: DemoPlan
    run: RunConfig
    bowl: BowlConfig
    food: FoodConfig
    robot: RobotConfig


@dataclass(frozen=True)
class DemoResult:
    """One bowl's scoops, in order: the recorded steps (None: the policy returned no target) and
    the score of each."""

    plan: DemoPlan
    takes: tuple[tuple[DemoSteps | None, ScoopResult], ...]
    fault: str | None


def record_demo(job: DemoJob) -> DemoResult:
    """Run one demo through the executor with a RecordingPolicy (in any process)."""
    from imrl_ctrl.episode import run_scoops  # heavy imports only where demos run
    from imrl_ctrl.telemetry import Telemetry

    cfg = job.run
    rec = RecordingPolicy(make_policy(cfg.policy, cfg.executor.policy_hz, cfg.seed)[0])
    takes: list[tuple[DemoSteps | None, ScoopResult]] = []
    # each scoop's steps are taken once it is scored (the next scoop's homing resets the recorder)
    res = run_scoops(cfg, job.bowl, job.food, job.robot, rec, Telemetry(), frames=False, masks=True,
                     on_scoop=lambda scoop, _t: takes.append((rec.take(), scoop)))
    return DemoResult(job.plan, tuple(takes), res.fault)


def _summary(cfg: RecordConfig, rows: list[tuple[str, int, bool]], writer: DemoWriter, seconds: float) -> str:
    demos, samples, wins = Counter[str](), Counter[str](), Counter[str]()
    for food, T, success in rows:
        demos[food] += 1
        samples[food] += T
        wins[food] += int(success)
    head = f"{'food':<12}{'demos':>7}{'samples':>9}{'successes':>11}"
    lines = [head, "-" * len(head)]
    for food in [*cfg.foods, "total"]:
        d = sum(demos.values()) if food == "total" else demos[food]
        s = sum(samples.values()) if food == "total" else samples[food]
        w = sum(wins.values()) if food == "total" else wins[food]
        if food == "total":
            lines.append("-" * len(head))
        lines.append(f"{food:<12}{d:>7}{s:>9}{w:>6} ({100 * w / d if d else 0:3.0f}%)")
    size_mb = writer.size_bytes / 1e6
    per = seconds / len(rows) if rows else float("nan")
    lines.append(
        f"wrote {writer.path}: {writer.demos} demos, {writer.samples} samples, {size_mb:.1f} MB, "
        f"{seconds:.0f} s ({per:.1f} s per demo)"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = resolve(args)
        bowl: BowlConfig = load_bowl(cfg.bowl)
        foods: dict[str, FoodConfig] = {name: load_food(name) for name in cfg.foods}
        robot: RobotConfig = load_robot(cfg.robot)
        safety = safety_json(cfg.safety)
        base = load_run(
            cfg.run,
            {
                "bowl": cfg.bowl,
                "policy": cfg.policy,
                "robot": cfg.robot,
                "safety": cfg.safety,
                "scoops": cfg.scoops_per_bowl,
                "realtime": False,
            },
        )
        base = RunConfig.model_validate(
            {**base.model_dump(), "sim": {**base.sim.model_dump(), "render_size_px": cfg.render_size_px}}
        )
        _, policy_desc = make_policy(base.policy, base.executor.policy_hz, base.seed)
        plans = plan_demos(cfg)
        engine = engine_from_args(args, args.workers)
        kwargs = {
            "record": cfg.model_dump(mode="json"),
            "run": base.model_dump(mode="json"),
            "bowl": bowl.model_dump(mode="json"),
            "foods": {n: f.model_dump(mode="json") for n, f in foods.items()},
            "robot": robot.model_dump(mode="json"),
            "safety": safety,
            "render_size_px": cfg.render_size_px,
            "policy": policy_desc,
            "cameras": {"eye_in_hand_rgb": "wrist_cam", "env_rgb": "env_cam"},
            "demo_seed": "seed * 1_000_000 + 1_000 * food_index + demo_index",
            "demos": [asdict(p) for p in plans],
        }
        writer = DemoWriter(cfg.out, env_args(kwargs), overwrite=args.overwrite)
    except (ConfigError, UsageError, RecordingError) as err:
        print(f"imrl-record: error: {err}", file=sys.stderr)
        return 2
    print(f"imrl-record: policy {policy_desc}")
    per = f", {cfg.scoops_per_bowl} sequential scoops each" if cfg.scoops_per_bowl > 1 else ""
    print(
        f"imrl-record: {len(plans)} bowls{per} ({cfg.demos_per_food} each of {', '.join(cfg.foods)}) in {bowl.name}, "
        f"fill {cfg.fill_range[0]:.2f}-{cfg.fill_range[1]:.2f}, {cfg.render_size_px} px, seed {cfg.seed} -> {cfg.out}"
    )
    from tqdm import tqdm

    jobs = [DemoJob(p, demo_run_config(base, p), bowl, foods[p.food], robot) for p in plans]
    rows: list[tuple[str, int, bool]] = []
    faults = 0
    t0 = time.perf_counter()
    bar = tqdm(total=len(plans), desc="bowls", unit="bowl", dynamic_ncols=True)

    def write(r: DemoResult) -> None:
        p = r.plan
        for i, (steps, scoop) in enumerate(r.takes):  # fill_fraction: the bowl's before its first scoop
            if steps is None:
                tqdm.write(f"imrl-record: bowl {p.index} ({p.food}, seed {p.seed}) scoop {i}: no step recorded, "
                           "skipped")
                continue
            writer.add_demo(steps, fill_fraction=p.fill_fraction, seed=p.seed, result=scoop, policy=cfg.policy,
                            scoop_index=i)
            rows.append((p.food, steps.num_samples, bool(scoop.success)))

    sink = OrderedSink(write, lambda r: r.plan.index)

    def on_demo(r: DemoResult) -> None:
        nonlocal faults
        p = r.plan
        if r.fault:
            faults += 1
            tqdm.write(f"imrl-record: demo {p.index} ({p.food}, seed {p.seed}): executor FAULTED: {r.fault}")
        sink(r)
        outcomes = "/".join(sc.outcome for _, sc in r.takes) or "unscored"
        bar.set_postfix_str(f"last: {p.food} {outcomes}, {sum(st.num_samples for st, _ in r.takes if st)} steps")
        bar.update(1)

    try:
        run_tasks(record_demo, jobs, engine, on_demo, initializer=init_worker, label=lambda j: f"demo {j.plan.index}")
    except KeyboardInterrupt:
        bar.close()
        print(_summary(cfg, rows, writer, time.perf_counter() - t0))
        print(f"imrl-record: interrupted; the {writer.demos} finished demos are kept in {writer.path}", file=sys.stderr)
        return 130
    except (SceneError, EngineError) as err:  # a scene that cannot be built; no Ray cluster at the address
        bar.close()
        print(f"imrl-record: error: {err} (the {writer.demos} finished demos are kept)", file=sys.stderr)
        return 2
    bar.close()
    print(_summary(cfg, rows, writer, time.perf_counter() - t0))
    if faults:
        print(f"imrl-record: the executor FAULTED in {faults} demos (recorded with their outcome)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
