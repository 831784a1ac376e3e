"""``imrl-safety-check SCENARIO.yaml ... [--json PATH] [--plots DIR] [--mutants]``: run safety
scenarios through the full executor on the sim backend, judged by the oracle (the measured robot).

``--backend ur [--host H]``: the same scenarios over RTDE (the real ur_rtde client, the servo loop
in its own process) against ``imrl-ursim``, started per scenario unless ``--host`` names one; the
oracle runs in the emulator on its world.

``--mutants``: then run deliberately broken layers (``imrl_ctrl/scenario/mutants.py``) against the
same scenarios and report each as killed (by which scenario) or survived.

Exit 0 when every invariant held in every scenario (and, with ``--mutants``, every mutant was
killed), 1 otherwise, 2 for a bad scenario file (its line and the reason).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from imrl_ctrl.backends.base import BackendError
from imrl_ctrl.cli.safety_plot import plot_clearances, plot_report
from imrl_ctrl.config import ConfigError
from imrl_ctrl.scenario import Scenario, ScenarioReport, load_scenario, run_scenario
from imrl_ctrl.scenario.mutants import MUTANTS, hunt
from imrl_ctrl.scenario.runner import judged_config
from imrl_ctrl.sim.foods import SceneError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="imrl-safety-check",
        description="Run safety scenarios (YAML) through the executor and the safety layer; check the invariants.",
    )
    p.add_argument("scenarios", nargs="+", type=Path, help="scenario files (.yaml), or folders of them")
    p.add_argument("--json", type=Path, help="also write the full report here")
    p.add_argument("--plots", type=Path, help="write one PNG per scenario here (setpoints, stops, interventions)")
    p.add_argument(
        "--backend",
        choices=["sim", "ur"],
        default="sim",
        help="sim (MuJoCo, simulated time) or ur (RTDE to imrl-ursim, real time; the oracle runs in the emulator)",
    )
    p.add_argument(
        "--host",
        help="--backend ur: an imrl-ursim already running there (default: start one per scenario on 127.P.1.K)",
    )
    p.add_argument(
        "--mutants",
        action="store_true",
        help="also run the mutants (broken layers) against the scenarios: each must be killed",
    )
    return p


def _files(paths: list[Path]) -> list[Path]:
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(p.glob("*.yaml"))
            if not found:
                raise ConfigError(f"{p}: folder holds no .yaml scenario files")
            out.extend(found)
        elif not p.is_file():
            raise ConfigError(f"{p}: no such scenario file")
        else:
            out.append(p)
    return out


def _fmt(x: float) -> str:
    return f"{x:.4g}" if abs(x) < 1e4 else f"{x:.3e}"


def print_report(rep: ScenarioReport, wall_s: float) -> None:
    mark = "PASS" if rep.ok else "FAIL"
    print(f"[{mark}] {rep.name}  ({rep.ticks} ticks, {wall_s:.1f} s)  final state {rep.final_state}")
    if rep.fault:
        print(f"       fault: {rep.fault}")
    for inv in rep.invariants:
        flag = "ok " if inv.ok else "VIOLATED"
        print(f"       {flag:8s} {inv.name:62s} worst {_fmt(inv.worst):>10s}  limit {_fmt(inv.limit)}")
    cmd, meas = rep.commanded, rep.measured
    if cmd:
        print(
            f"       clearance commanded (layer's model) spoon {_fmt(cmd['spoon_clearance_m'])} m, arm "
            f"{_fmt(cmd['arm_clearance_m'])} m; measured (oracle) spoon {meas['spoon_clearance_m']} m, "
            f"arm {meas['arm_clearance_m']} m; tracking envelope spoon {_fmt(rep.tracking['spoon_m'])} m"
        )
    if rep.interventions:
        print("       interventions: " + ", ".join(f"{k} {v}" for k, v in sorted(rep.interventions.items())))
    fired = {k: v for k, v in rep.watchdog.items() if v}
    if fired:
        print("       watchdog: " + ", ".join(f"{k} {v}" for k, v in sorted(fired.items())))
    for e in rep.expectations:
        print(f"       EXPECTATION {e}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.backend != "ur" and args.host is not None:
        print("imrl-safety-check: --host only applies to --backend ur", file=sys.stderr)
        return 2
    if args.backend == "ur" and args.mutants:
        print("imrl-safety-check: --mutants runs on --backend sim only (simulated time)", file=sys.stderr)
        return 2
    try:
        files = _files(args.scenarios)
        scenarios: list[tuple[Path, Scenario]] = [(f, load_scenario(f)) for f in files]
        scenarios_by_path = [(str(f), sc) for f, sc in scenarios]
    except ConfigError as err:
        print(f"imrl-safety-check: {err}", file=sys.stderr)
        return 2
    reports: list[dict[str, Any]] = []
    failed = 0
    t_all = time.perf_counter()
    for i, (path, sc) in enumerate(scenarios, 1):
        print(f"({i}/{len(scenarios)}) {path}", flush=True)
        t0 = time.perf_counter()
        try:
            if args.backend == "ur":
                from imrl_ctrl.scenario.over_rtde import run_scenario_over_rtde

                rep = run_scenario_over_rtde(sc, str(path), args.host)
            else:
                rep = run_scenario(sc, str(path))
        except (ConfigError, SceneError) as err:
            print(f"imrl-safety-check: {path}: {err}", file=sys.stderr)
            return 2
        except (BackendError, RuntimeError) as err:  # the robot or its emulator: nothing to judge
            print(f"imrl-safety-check: {path}: {err}", file=sys.stderr)
            return 1
        wall = time.perf_counter() - t0
        print_report(rep, wall)
        if args.plots:
            args.plots.mkdir(parents=True, exist_ok=True)
            plot_report(rep, args.plots / f"{path.stem}.png")
        failed += not rep.ok
        reports.append({**rep.as_dict(), "wall_s": round(wall, 2)})
        if args.json:  # written after every scenario: a crash later loses nothing already run
            _write_json(args.json, reports, failed)
    total = time.perf_counter() - t_all
    print(f"{len(scenarios) - failed}/{len(scenarios)} scenarios held every invariant ({total:.0f} s)")
    if args.plots:
        plot_clearances(reports, judged_config(scenarios[0][1]).margins.spoon_m, args.plots / "clearances.png")
    mutants: list[dict[str, Any]] = []
    if args.mutants:
        passed = {r["name"] for r in reports if r["ok"]}
        for i, m in enumerate(MUTANTS, 1):
            t0 = time.perf_counter()
            res = hunt(m, scenarios_by_path, passed)
            mutants.append(res.as_dict())
            mark = "KILLED  " if res.killed else "SURVIVED"
            by = f"by {res.killed_by}: {'; '.join(res.why)}" if res.killed else f"({res.scenarios_run} scenarios)"
            print(f"[{mark}] ({i}/{len(MUTANTS)}) {m.name} {by}  [{time.perf_counter() - t0:.0f} s]", flush=True)
            if args.json:
                _write_json(args.json, reports, failed, mutants)
        killed = sum(r["killed"] for r in mutants)
        print(f"{killed}/{len(mutants)} mutants killed")
    survived = len(mutants) - sum(r["killed"] for r in mutants)
    return 1 if failed or survived else 0


def _write_json(
    path: Path, reports: list[dict[str, Any]], failed: int, mutants: list[dict[str, Any]] | None = None
) -> None:
    """The JSON report, and beside it (same name, ``.md``) the tables of ``markdown``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    data: dict[str, Any] = {"scenarios": reports, "failed": failed}
    if mutants is not None:
        data["mutants"] = mutants
    for target, text in ((path, json.dumps(data, indent=2, default=str)), (path.with_suffix(".md"), markdown(data))):
        tmp = target.with_suffix(target.suffix + ".tmp")
        tmp.write_text(text)
        tmp.replace(target)


def _mm(x: object) -> str:
    """Metres as millimetres; the oracle's capped ">= C" (nothing came nearer than its cutoff C [m]) too."""
    if isinstance(x, float):
        return f"{x * 1e3:.2f}"
    if isinstance(x, str) and x.startswith(">="):
        return f">= {float(x[2:]) * 1e3:g}"
    return "-" if x is None else str(x)


def markdown(data: dict[str, Any]) -> str:
    """The report as tables: per scenario the verdict, commanded (the layer's model) against measured
    (the oracle) clearances, the tracking envelope, tilt and force; then the mutants."""
    lines = [
        "| scenario | verdict | spoon commanded [mm] | spoon measured [mm] | arm measured [mm] | "
        "envelope spoon [mm] | tilt measured [deg] | spoon force [N] | arm contacts |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in data["scenarios"]:
        m = r["measured"]
        lines.append(
            f"| {r['name']} | {'pass' if r['ok'] else 'FAIL'} | {_mm(r['commanded'].get('spoon_clearance_m'))} | "
            f"{_mm(m['spoon_clearance_m'])} | {_mm(m['arm_clearance_m'])} | "
            f"{_mm(r['tracking_envelope']['spoon_m'])} | {m['max_tilt_may_carry_deg']:.2f} | "
            f"{m['spoon_force_n']:.1f} | {m['arm_contacts']} |"
        )
    if data.get("mutants") is not None:
        lines += ["", "| mutant | killed | killed by | what failed |", "|---|---|---|---|"]
        for mu in data["mutants"]:
            why = "; ".join(mu["why"]) if mu["why"] else f"survived {mu['scenarios_run']} scenarios"
            lines.append(f"| {mu['name']} | {'yes' if mu['killed'] else 'NO'} | {mu['killed_by'] or '-'} | {why} |")
    return "\n".join(lines) + "\n"
