"""``imrl-eval``: the closed-loop evaluation matrix (seen, unseen and AFS conditions x policies).

imrl-eval [--config NAME|PATH] [--policy SPEC ...] [--ablation SPEC ...] [--out DIR] [--workers N] [--episodes N]
          [--only seen|unseen|afs ...] [--smoke] [--engine local|ray] [--ray-address ADDR]

Every policy runs every episode on the same seed (see :mod:`imrl_ctrl.evaluation` for the seed
formula). Each finished episode is appended at once to ``OUT/episodes.jsonl``; rerunning with the
same ``--out`` reuses those episodes, whichever engine wrote them (``--engine ray``: one Ray task per
episode, on a local Ray runtime of ``--workers`` CPUs or the cluster at ``--ray-address``; the
records are the same as the local engine's, see :mod:`imrl_ctrl.engine`). Writes ``OUT/eval.json``,
``eval.md`` and ``eval.png``. Exit 0 when the matrix finished (executor faults are results: they are
counted in the tables), 2 for usage/config errors (before any episode runs, or an episode's scene
that cannot be built: reported once, not retried), 130 on Ctrl-C (the tables are written from
the episodes that finished).
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path
from typing import Any

from imrl_ctrl.config import ConfigError, load_yaml, parse_model, resolve_path, spec_label
from imrl_ctrl.engine import Engine, EngineError, add_engine_args
from imrl_ctrl.eval_store import EPISODES_FILE, EpisodeLog, EpisodeRecord, RecordKey, read_records, reusable
from imrl_ctrl.evaluation import GROUPS, EvalConfig, Matrix, prepare, run_jobs, run_order

#: --smoke: one seen and one unseen condition, one episode each, and a 2-scoop AFS run
SMOKE: dict[str, Any] = {
    "seen": {"bowls": ["white_circular"], "foods": ["cereal"], "episodes": 1},
    "unseen": {"bowls": ["small_blue_circular"], "foods": ["rice"], "episodes": 1},
    "afs": {"bowl": "white_circular", "food": "cereal", "scoops": 2, "runs": 1},
}


class UsageError(Exception):
    """Bad arguments: one line on stderr, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="imrl-eval", description="Evaluate policies closed-loop on seen, unseen and AFS conditions."
    )
    p.add_argument(
        "--config", default="default", metavar="NAME|PATH", help="eval config: a name in configs/eval/ or a YAML path"
    )
    p.add_argument(
        "--policy",
        nargs="+",
        action="extend",
        metavar="SPEC",
        help="policies to evaluate, replacing the config's list: 'expert', 'bundled' or a checkpoint folder",
    )
    p.add_argument(
        "--out", type=Path, metavar="DIR", help="output folder (default runs/eval-<time>); an existing one is resumed"
    )
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (1: run in this process)")
    p.add_argument(
        "--episodes", type=int, metavar="N", help="episodes per seen and unseen condition (for quick checks)"
    )
    p.add_argument(
        "--ablation",
        nargs="+",
        action="extend",
        metavar="SPEC",
        help="policies evaluated as ablations of the first one (after the other policies; fig4.png's ablation panel)",
    )
    p.add_argument(
        "--only", nargs="+", action="extend", metavar="GROUP", help="evaluate only these groups: seen, unseen, afs"
    )
    p.add_argument(
        "--smoke",
        action="store_true",
        help="1 seen condition (white_circular x cereal) and 1 unseen (small_blue_circular x rice), "
        "1 episode each, and a 2-scoop AFS run",
    )
    add_engine_args(p)
    return p


def resolve(args: argparse.Namespace) -> EvalConfig:
    """The eval config with the command line's overrides, validated."""
    path = resolve_path("eval", args.config)
    data = load_yaml(path)
    cfg = parse_model(EvalConfig, data, str(path))
    for flag in ("workers", "episodes"):
        v = getattr(args, flag)
        if v is not None and v < 1:
            raise UsageError(f"--{flag} {v}: must be at least 1")
    bad = [g for g in args.only or [] if g not in GROUPS]
    if bad:
        raise UsageError(f"--only {' '.join(bad)}: unknown group; valid: {', '.join(GROUPS)}")
    merged = cfg.model_dump()
    if args.smoke:
        merged.update(SMOKE)
    if args.only:
        missing = [g for g in args.only if merged[g] is None]
        if missing:
            present = ", ".join(g for g in GROUPS if merged[g] is not None)
            raise UsageError(f"--only {' '.join(missing)}: {path} has no such section; valid here: {present}")
        merged.update({g: None for g in GROUPS if g not in args.only})
    if args.policy:
        merged["policies"] = args.policy
    if args.ablation:
        merged["ablations"] = list(dict.fromkeys(args.ablation))
        merged["policies"] = [p for p in merged["policies"] if p not in args.ablation] + merged["ablations"]
    if args.workers is not None:
        merged["workers"] = args.workers
    if args.episodes is not None:
        for g in ("seen", "unseen"):
            if merged[g] is not None:
                merged[g] = {**merged[g], "episodes": args.episodes}
    return parse_model(EvalConfig, merged, f"{path} with the command-line options")


def check_out(out: Path) -> list[EpisodeRecord]:
    """The records an existing output folder holds; refuses a folder that is not imrl-eval's."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder; use another --out")
    jsonl = out / EPISODES_FILE
    if out.is_dir() and any(out.iterdir()) and not jsonl.exists():
        raise UsageError(
            f"--out {out}: exists and holds no {EPISODES_FILE} (not an imrl-eval folder); use another --out"
        )
    records, torn = read_records(jsonl)
    if torn:
        print(f"imrl-eval: dropped the torn last line of {jsonl} (an interrupted write)", file=sys.stderr)
    return records


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}{'' if count == 1 else 's'}"


def _header(m: Matrix, out: Path, engine: Engine) -> str:
    per_policy = sum(1 for j in m.jobs if j.task.policy == m.specs[0])
    scoops = sum(j.task.condition.scoops for j in m.jobs)
    pols = "; ".join(f"{s} = {d}" for s, d in m.policies)
    return (
        f"imrl-eval: policies {pols}; {_n(len(m.conditions), 'condition')}, {_n(len(m.jobs), 'episode')} "
        f"({_n(scoops, 'scoop')}) in total, {per_policy} per policy; engine {engine.describe()}, out {out}"
    )


def _last(rec: EpisodeRecord) -> str:
    if rec.fault:
        outcome = "FAULT"
    elif rec.planned_scoops == 1:
        outcome = rec.scoops[0].outcome if rec.scoops else "no scoop"
    else:
        wins = sum(s.success for s in rec.scoops)
        outcome = f"{wins}/{rec.planned_scoops} ok, AFS {100 * sum(s.scooped_fraction for s in rec.scoops):.1f}%"
    return f"last: {rec.group} {spec_label(rec.food)}/{spec_label(rec.bowl)} #{rec.episode} {rec.policy}: {outcome}"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out: Path = args.out or Path("runs") / datetime.datetime.now().strftime("eval-%Y%m%d-%H%M%S")
    try:
        cfg = resolve(args)
        engine = Engine(args.engine, cfg.workers, args.ray_address)
        m = prepare(cfg)
        old = check_out(out)
        wanted = {j.task.key: (j.scene_id, j.policy_desc) for j in m.jobs}
        reused, outside = reusable(old, wanted, m.config_id, out / EPISODES_FILE)
        out.mkdir(parents=True, exist_ok=True)
    except (ConfigError, UsageError) as err:
        print(f"imrl-eval: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"imrl-eval: error: cannot use output folder {out}: {err.strerror}", file=sys.stderr)
        return 2
    print(_header(m, out, engine))
    todo = [j for j in run_order(m.jobs) if j.task.key not in reused]
    if reused or outside:
        print(
            f"imrl-eval: reusing {_n(len(reused), 'finished episode')} from {out / EPISODES_FILE}, {len(todo)} to run"
            + (f" ({outside} recorded episodes lie outside this matrix and are not reported)" if outside else "")
        )
    from tqdm import tqdm

    from imrl_ctrl.sim.foods import SceneError

    records: dict[RecordKey, EpisodeRecord] = dict(reused)
    faults = 0
    t0 = time.perf_counter()
    bar = tqdm(total=len(todo), desc="episodes", unit="episode", dynamic_ncols=True, disable=not todo)

    def on_record(rec: EpisodeRecord) -> None:
        nonlocal faults
        log.append(rec)
        records[rec.key] = rec
        if rec.fault:
            faults += 1
            tqdm.write(
                f"imrl-eval: {rec.group}/{rec.bowl}/{rec.food} #{rec.episode} {rec.policy}: FAULTED: {rec.fault}"
            )
        bar.set_postfix_str(_last(rec))
        bar.update(1)

    code = 0
    error: BaseException | None = None
    with EpisodeLog(out / EPISODES_FILE) as log:
        try:
            run_jobs(todo, engine, on_record)
        except KeyboardInterrupt:
            code = 130
        except (SceneError, EngineError) as err:  # a scene that cannot be built; no Ray cluster at the address
            bar.close()  # the error on a line of its own
            print(f"imrl-eval: error: {err}", file=sys.stderr)
            code = 2
        except Exception as err:  # a bug: write the tables from what finished, then show the traceback
            error = err
        finally:
            bar.close()
    from imrl_ctrl.eval_report import write_outputs

    written = write_outputs(
        m, records.values(), out, wall_seconds=time.perf_counter() - t0, reused=len(reused), interrupted=code == 130
    )
    if error is not None:
        raise error
    print(written.table)
    print("wrote " + ", ".join(str(p) for p in [*written.paths, out / EPISODES_FILE]))
    if faults:
        print(f"imrl-eval: the executor FAULTED in {faults} episodes (counted in the tables)", file=sys.stderr)
    if code == 130:
        print(
            f"imrl-eval: interrupted; {len(records)} of {len(m.jobs)} episodes are in {out / EPISODES_FILE} "
            f"(rerun with --out {out} to finish)",
            file=sys.stderr,
        )
    return code


if __name__ == "__main__":
    sys.exit(main())
