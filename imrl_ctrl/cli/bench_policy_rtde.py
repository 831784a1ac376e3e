"""The bundled policy over RTDE against ``--backend sim`` on the same seeds (``imrl-bench-rtde
--policy-sur SEED ...``).

Per seed, the same scene (bowl, food, fill, seed: the emulator settles the food as ``imrl-run``
does) three ways:
- ``sim``: ``imrl-run --backend sim`` (the Quickstart: simulated time, frames rendered at each
  observation's own state);
- ``sim_realtime``: the same with ``--realtime`` (physics in the servo process, paced to the wall);
- ``rtde``: ``imrl-run --backend ur --camera ursim --score`` against ``imrl-ursim --food`` (its
  frames over the wire, its physics at its own real-time factor, the scoops scored there).

Writes ``policy_over_rtde.json`` and ``.md``: each scoop's outcome, the SURs, the emulator's
real-time factor and the frames' ages when the policy saw them.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from imrl_ctrl.config import RtdeConfig, load_bowl, load_food, load_robot, load_run


def _sur(outcomes: list[str]) -> float | None:
    return sum(o == "success" for o in outcomes) / len(outcomes) if outcomes else None


def _sim(seed: int, scoops: int, realtime: bool, food: str) -> dict[str, Any]:
    from imrl_ctrl.episode import run_scoops
    from imrl_ctrl.policy_factory import make_policy
    from imrl_ctrl.telemetry import Telemetry

    cfg = load_run("default", {"seed": seed, "scoops": scoops, "realtime": realtime, "food": food})
    policy, _ = make_policy(cfg.policy, cfg.executor.policy_hz, seed)
    t0 = time.perf_counter()
    r = run_scoops(
        cfg, load_bowl(cfg.bowl), load_food(cfg.food), load_robot(cfg.robot), policy, Telemetry(), frames=False
    )
    outcomes = [s.outcome for s in r.scoops]
    return {"outcomes": outcomes, "sur": _sur(outcomes), "fault": r.fault, "wall_s": time.perf_counter() - t0}


def _rtde(seed: int, scoops: int, food: str) -> dict[str, Any]:
    from imrl_ctrl.policy_factory import make_policy
    from imrl_ctrl.telemetry import Telemetry
    from imrl_ctrl.ur_session import run_sensors, run_ur_scoops
    from imrl_ctrl.ursim.client import Ursim, loopback_address

    cfg = load_run("default", {"seed": seed, "scoops": scoops, "realtime": True, "backend": "ur", "food": food})
    host = loopback_address()
    rtde = RtdeConfig(host=host, camera="ursim")
    policy, _ = make_policy(cfg.policy, cfg.executor.policy_hz, seed)
    t0 = time.perf_counter()
    with Ursim(host, "--bowl", cfg.bowl, "--food", cfg.food, "--seed", str(seed)) as u:
        with run_sensors(rtde, frames=True, score=True) as (cameras, judge):
            run = run_ur_scoops(
                cfg, rtde, load_bowl(cfg.bowl), load_food(cfg.food), load_robot(cfg.robot), policy, Telemetry(),
                cameras=cameras, judge=judge,
            )  # fmt: skip
        with u.control() as ctl:
            st = ctl.call("state")
    ages = np.asarray(run.frame_ages_s) * 1e3 if run.frame_ages_s else np.zeros((0, 2))
    outcomes = [s.outcome for s in run.results]
    return {
        "outcomes": outcomes,
        "sur": _sur(outcomes),
        "fault": run.fault,
        "wall_s": time.perf_counter() - t0,
        "emulator_realtime_factor": st["realtime_factor"],
        "emulator_late_ticks": st["late_ticks"],
        "emulator_stop_reason": st["stop_reason"],
        "emulator_ticks": st["ticks"],
        "frames_served": st["frames_served"],
        "frame_age_ms_p50": float(np.percentile(ages.max(axis=1), 50)) if len(ages) else None,
        "frame_age_ms_p99": float(np.percentile(ages.max(axis=1), 99)) if len(ages) else None,
        "policy_observations": len(ages),
    }


def _table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| seed | sim | sim --realtime | RTDE (imrl-ursim) | emulator RTF | frame age p50 / p99 [ms] |",
        "|---:|---|---|---|---:|---:|",
    ]
    for r in rows:
        cells = []
        for k in ("sim", "sim_realtime", "rtde"):
            o = r[k]
            s = ", ".join(o["outcomes"]) or "-"
            cells.append(s + (f" (FAULTED: {o['fault'][:60]})" if o["fault"] else ""))
        rt = r["rtde"]
        p50, p99 = rt["frame_age_ms_p50"], rt["frame_age_ms_p99"]
        age = "-" if p50 is None else f"{p50:.0f} / {p99:.0f}"
        lines.append(f"| {r['seed']} | {' | '.join(cells)} | {rt['emulator_realtime_factor']:.2f} | {age} |")
    return "\n".join(lines)


def policy_sur(seeds: list[int], scoops: int, out: Path, food: str | None = None) -> int:
    """Run the comparison (``food``: default the run config's); writes ``out/policy_over_rtde.json``
    and ``.md``. Exit 0."""
    food = food or load_run().food
    rows: list[dict[str, Any]] = []
    for i, seed in enumerate(seeds):
        t0 = time.perf_counter()
        row: dict[str, Any] = {"seed": seed, "sim": _sim(seed, scoops, False, food)}
        row["sim_realtime"] = _sim(seed, scoops, True, food)
        row["rtde"] = _rtde(seed, scoops, food)
        rows.append(row)
        eta = (time.perf_counter() - t0) * (len(seeds) - i - 1)
        print(
            f"seed {seed} ({i + 1}/{len(seeds)}, ETA {eta:.0f} s): sim {row['sim']['outcomes']}, "
            f"realtime {row['sim_realtime']['outcomes']}, rtde {row['rtde']['outcomes']} "
            f"(RTF {row['rtde']['emulator_realtime_factor']:.2f})",
            flush=True,
        )
    summary = {k: _sur([o for r in rows for o in r[k]["outcomes"]]) for k in ("sim", "sim_realtime", "rtde")}
    doc = {"food": food, "seeds": seeds, "scoops": scoops, "sur": summary, "runs": rows}
    (out / "policy_over_rtde.json").write_text(json.dumps(doc, indent=2))
    head = f"{food}, {scoops} scoops a seed; SUR over all scoops: " + ", ".join(
        f"{k} {'-' if v is None else f'{100 * v:.0f} %'}" for k, v in summary.items()
    )
    (out / "policy_over_rtde.md").write_text(f"{head}\n\n{_table(rows)}\n")
    print(head)
    print(f"wrote {out}/policy_over_rtde.json, policy_over_rtde.md")
    return 0
