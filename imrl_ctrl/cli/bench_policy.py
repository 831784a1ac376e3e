"""``imrl-bench-policy``: the learned policy's ``act()`` latency on one CPU thread.

Runs one scoop of the policy in the sim (white_circular x cereal by default) and keeps the frames
and joint positions it saw; then replays them through ``act`` ``--repeats`` times (a fresh scoop
each time) and reports the p50/p90/p99 of the steps after a scoop's first, and the first steps'
median (the first step also segments the environment frame for the scoop point). Rendering is
not part of ``act`` and is not counted. Writes ``bench_policy.json`` to ``--out``.

    imrl-bench-policy [--policy bundled|PATH] [--repeats 5] [--threads 1] [--out DIR]
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path
from typing import Any

from imrl_ctrl.config import ConfigError, load_bowl, load_food, load_robot, load_run
from imrl_ctrl.policy_factory import LearnedPolicy, make_policy
from imrl_ctrl.types import JointTarget, Observation


class _Capture:
    """Wraps a LearnedPolicy and keeps what its runtime got at every step."""

    def __init__(self, inner: LearnedPolicy) -> None:
        self.inner = inner
        self.name = inner.name
        self.needs_frames = True
        self.frames: list[dict[str, Any]] = []

    def reset(self, *, seed: int | None = None) -> None:
        self.inner.reset(seed=seed)

    def act(self, obs: Observation) -> JointTarget | None:
        if obs.frames is not None:
            self.frames.append(self.inner.runtime_inputs(obs))
        return self.inner.act(obs)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imrl-bench-policy", description="Time the learned policy's act().")
    p.add_argument("--policy", default="bundled", help="'bundled' or a policy folder imrl-train wrote")
    p.add_argument("--food", default="cereal", help="food of the scoop whose frames are replayed")
    p.add_argument("--repeats", type=int, default=5, help="replays of the scoop's frames")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--out", type=Path, help="output folder (default runs/bench-policy-<time>)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.repeats < 1 or args.threads < 1:
            raise ConfigError("--repeats and --threads must be at least 1")
        cfg = load_run("default", {"policy": args.policy, "food": args.food, "scoops": 1})
        policy, desc = make_policy(cfg.policy, cfg.executor.policy_hz, cfg.seed)
        if not isinstance(policy, LearnedPolicy):
            raise ConfigError(f"--policy {args.policy}: not a learned policy; give 'bundled' or a policy folder")
    except ConfigError as err:
        print(f"imrl-bench-policy: error: {err}", file=sys.stderr)
        return 2
    import torch

    from imrl_ctrl.episode import run_scoops
    from imrl_ctrl.telemetry import Telemetry
    from policies.runtime import act_latency

    torch.set_num_threads(args.threads)
    cap = _Capture(policy)
    print(f"imrl-bench-policy: {desc}; one scoop of {args.food} to collect frames ...")
    res = run_scoops(
        cfg, load_bowl(cfg.bowl), load_food(cfg.food), load_robot(cfg.robot), cap, Telemetry(), frames=False
    )
    stats = act_latency(policy.runtime, cap.frames, args.repeats)
    in_loop = res.loop.get("policy_act_ms", {})
    result: dict[str, Any] = {
        "policy": desc,
        "threads": args.threads,
        "act": stats,
        "in_loop_observe_and_act_ms": in_loop,
        "scoop": res.scoops[0].as_dict() if res.scoops else None,
        "torch": torch.__version__,
    }
    out = args.out or Path("runs") / datetime.datetime.now().strftime("bench-policy-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_policy.json").write_text(json.dumps(result, indent=2))
    print(
        f"act() on {args.threads} thread(s), {stats['steps']} steps: p50 {stats['p50_ms']:.1f} ms, "
        f"p90 {stats['p90_ms']:.1f} ms, p99 {stats['p99_ms']:.1f} ms; first step of a scoop (segments the env "
        f"frame) {stats['first_step_p50_ms']:.1f} ms"
    )
    if in_loop:
        print(f"in the executor's policy loop (rendering both cameras + act): p50 {in_loop['p50']:.1f} ms")
    print(f"wrote {out}/bench_policy.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
