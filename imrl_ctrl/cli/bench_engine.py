"""``imrl-bench-engine``: the cost of ``--engine ray`` against the local pool, on this machine.

imrl-bench-engine [--episodes N] [--policy SPEC ...] [--out docs/bench_engine.json]

Runs the same N one-scoop smoke-sized episodes (seen: white_circular x cereal; the expert by
default) four ways: local 1 worker (in this process), local 2 workers (spawn pool), Ray with a
local runtime of 1 CPU and of 2 CPUs; Ray's runtime start is timed apart from the episodes. It
checks that every way gives the same records (minus their wall-clock fields), and writes the wall
times, the per-episode overhead of Ray against the local engine with as many workers, the 1 vs 2
worker speed-up and a projection of the full comparison (configs/eval/default.yaml) onto N nodes.
A benchmark, not a test: the numbers move with the load on the machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from imrl_ctrl.config import load_yaml, parse_model, resolve_path
from imrl_ctrl.engine import Engine, session
from imrl_ctrl.eval_store import EpisodeRecord
from imrl_ctrl.evaluation import ConditionSetConfig, EvalConfig, Job, conditions, plan, prepare, run_jobs

TIMING = ("act_ms_p50", "act_ms_p99", "wall_seconds")
WAYS: tuple[tuple[str, str, int], ...] = (
    ("local_1", "local", 1),
    ("local_2", "local", 2),
    ("ray_1", "ray", 1),
    ("ray_2", "ray", 2),
)


def _outcome(r: EpisodeRecord) -> dict[str, Any]:
    d = r.to_json()
    return {k: v for k, v in d.items() if k not in TIMING}


def _run(jobs: list[Job], kind: str, workers: int) -> dict[str, Any]:
    engine = Engine("ray" if kind == "ray" else "local", workers)
    records: list[EpisodeRecord] = []
    t0 = time.perf_counter()
    with session(engine):
        t1 = time.perf_counter()
        run_jobs(jobs, engine, records.append)
        t2 = time.perf_counter()
    compute = sum(r.wall_seconds for r in records)
    return {
        "engine": kind,
        "workers": workers,
        "startup_s": round(t1 - t0, 3),
        "episodes_s": round(t2 - t1, 3),
        "episode_compute_s": round(compute, 3),
        # the wall time not spent inside episodes (worker start, imports, transfer, scheduling), per episode:
        # less moved by the machine's load than the wall times themselves
        "outside_per_episode_s": round((t2 - t1 - compute / min(workers, len(jobs))) / len(jobs), 3),
        "records": sorted((_outcome(r) for r in records), key=lambda d: json.dumps(d, sort_keys=True)),
    }


def project(
    per_scoop_s: dict[str, float], overhead_s: float, nodes: list[int], cores_per_node: int, cfg: EvalConfig
) -> list[dict[str, Any]]:
    """The wall time of ``cfg``'s matrix on N nodes: an episode of policy P costs its scoops x
    ``per_scoop_s[P]`` + ``overhead_s`` on one core, tasks packed greedily longest first."""
    costs = sorted((t.condition.scoops * per_scoop_s[t.policy] + overhead_s for t in plan(cfg)), reverse=True)
    rows = []
    for n in nodes:
        slots = [0.0] * (n * cores_per_node)
        for c in costs:
            i = min(range(len(slots)), key=slots.__getitem__)
            slots[i] += c
        rows.append({"nodes": n, "cores": n * cores_per_node, "wall_s": round(max(slots), 1)})
    return rows


#: one imrl-train run (representation + BC) on one core of this machine [s] (README: 617 s)
TRAIN_S = 617.0


def project_comparison(
    per_scoop_s: float,
    overhead_s: float,
    train_s: float,
    policies: int,
    nodes: list[int],
    cores_per_node: int,
    cfg: EvalConfig,
) -> list[dict[str, Any]]:
    """The paper's comparison on N nodes: ``policies`` learned policies, each trained (``train_s``
    on one core) and then evaluated on ``cfg``'s matrix (its episodes start once its training ended);
    trainings first, then episodes longest first, each on the core free soonest."""
    per_policy = [c.scoops * per_scoop_s + overhead_s for c in conditions(cfg) for _ in range(c.episodes)]
    rows = []
    for n in nodes:
        free = [0.0] * (n * cores_per_node)
        ready = []
        for _ in range(policies):
            i = min(range(len(free)), key=free.__getitem__)
            free[i] += train_s
            ready.append(free[i])
        jobs = sorted(((cost, p) for p in range(policies) for cost in per_policy), reverse=True)
        for cost, p in jobs:
            i = min(range(len(free)), key=free.__getitem__)
            free[i] = max(free[i], ready[p]) + cost
        rows.append({"nodes": n, "cores": n * cores_per_node, "wall_s": round(max(free), 1)})
    return rows


def scoop_costs(cfg: EvalConfig) -> dict[str, float]:
    """One core's seconds per scoop of each of ``cfg``'s policies: one seen one-scoop episode each,
    in this process (the episode's own wall_seconds)."""
    seen = ConditionSetConfig(bowls=["white_circular"], foods=["cereal"], episodes=1)
    one = EvalConfig(policies=cfg.policies, run=cfg.run, safety=cfg.safety, fill_fraction=cfg.fill_fraction, seen=seen)
    records: list[EpisodeRecord] = []
    run_jobs(prepare(one).jobs, Engine(), records.append)
    return {r.policy: r.wall_seconds for r in records}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="imrl-bench-engine", description="Ray against the local pool, same episodes.")
    p.add_argument("--episodes", type=int, default=4, help="one-scoop episodes per way (default 4)")
    p.add_argument("--policy", nargs="+", default=["expert"], help="policies (default: expert)")
    p.add_argument("--cores-per-node", type=int, default=16, help="for the cluster projection (default 16)")
    p.add_argument("--out", type=Path, default=Path("docs/bench_engine.json"), help="the JSON written")
    args = p.parse_args(argv)
    if args.episodes < 2:
        print("imrl-bench-engine: error: --episodes must be at least 2 (2 workers need 2 episodes)", file=sys.stderr)
        return 2
    seen = ConditionSetConfig(bowls=["white_circular"], foods=["cereal"], episodes=args.episodes)
    cfg = EvalConfig(policies=args.policy, seen=seen)
    jobs = prepare(cfg).jobs
    results = {}
    for name, kind, workers in WAYS:
        print(f"imrl-bench-engine: {name}: {len(jobs)} episodes ...", flush=True)
        results[name] = _run(jobs, kind, workers)
        r = results[name]
        print(f"  startup {r['startup_s']:.2f} s, episodes {r['episodes_s']:.2f} s", flush=True)
    same = all(r["records"] == results["local_1"]["records"] for r in results.values())
    n = len(jobs)
    per_ep = {k: r["episodes_s"] / n for k, r in results.items()}
    summary = {
        "same_records": same,
        "per_episode_s": {k: round(v, 3) for k, v in per_ep.items()},
        "ray_over_local_1": round(results["ray_1"]["episodes_s"] / results["local_1"]["episodes_s"], 3),
        "ray_over_local_2": round(results["ray_2"]["episodes_s"] / results["local_2"]["episodes_s"], 3),
        "ray_overhead_per_episode_s_1": round(per_ep["ray_1"] - per_ep["local_1"], 3),
        "ray_overhead_per_episode_s_2": round(per_ep["ray_2"] - per_ep["local_2"], 3),
        "speedup_2_over_1_local": round(results["local_1"]["episodes_s"] / results["local_2"]["episodes_s"], 3),
        "speedup_2_over_1_ray": round(results["ray_1"]["episodes_s"] / results["ray_2"]["episodes_s"], 3),
        "ray_startup_s": results["ray_2"]["startup_s"],
        "outside_per_episode_s": {k: r["outside_per_episode_s"] for k, r in results.items()},
        "ray_extra_outside_per_episode_s_2": round(
            results["ray_2"]["outside_per_episode_s"] - results["local_2"]["outside_per_episode_s"], 3
        ),
    }
    default = parse_model(EvalConfig, load_yaml(resolve_path("eval", "default")), "configs/eval/default.yaml")
    print(f"imrl-bench-engine: one episode of each of {default.policies} for the projection ...", flush=True)
    per_scoop = scoop_costs(default)
    overhead = max(0.0, float(results["ray_2"]["outside_per_episode_s"]))
    nodes = [1, 2, 4, 8, 16]
    rows = project(per_scoop, overhead, nodes, args.cores_per_node, default)
    projection = {
        "assumptions": (
            "configs/eval/default.yaml; one core's cost per scoop of each policy measured on one seen one-scoop "
            "episode (per_scoop_s); an AFS run of K scoops costs K x that; Ray's measured time outside episodes "
            "(outside_per_episode_s of ray_2, floored at 0) added to every episode; "
            f"{args.cores_per_node} cores per node, one episode per core, tasks packed longest first; Ray's "
            "startup, the driver and the report ignored; the nodes as fast as this machine"
        ),
        "per_scoop_s": {k: round(v, 3) for k, v in per_scoop.items()},
        "episodes": len(plan(default)),
        "one_core_s": round(sum(t.condition.scoops * per_scoop[t.policy] for t in plan(default)), 1),
        "rows": rows,
    }
    comparison_rows = project_comparison(
        per_scoop.get("bundled", max(per_scoop.values())), overhead, TRAIN_S, 10, nodes, args.cores_per_node, default
    )
    comparison = {
        "assumptions": (
            "the paper's comparison: 10 learned policies (IMRL, four baselines and three ablations are 8: about ten), "
            f"each one imrl-train run of {TRAIN_S:.0f} s on one core (README), then configs/eval/default.yaml's "
            "episodes of that policy at the bundled policy's per-scoop cost; the data (imrl-food-images, "
            "imrl-record: 21 min here, also tasks) made once beforehand and not counted; otherwise as above"
        ),
        "policies": 10,
        "rows": comparison_rows,
    }
    projection["comparison"] = comparison
    doc = {
        "command": "imrl-bench-engine " + " ".join(argv if argv is not None else sys.argv[1:]),
        "episodes": n,
        "policies": args.policy,
        "ways": {k: {kk: vv for kk, vv in r.items() if kk != "records"} for k, r in results.items()},
        "summary": summary,
        "projection": projection,
        "note": "a shared 2-core machine: another process's load moves these numbers",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    for row, crow in zip(rows, comparison_rows, strict=True):
        print(
            f"  {row['nodes']:>3} nodes ({row['cores']} cores): eval {row['wall_s'] / 60:.1f} min, "
            f"the 10-policy comparison {crow['wall_s'] / 60:.1f} min"
        )
    print(f"wrote {args.out}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
