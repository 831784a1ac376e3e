"""``imrl-sweep``: train a list of policy variants x seeds as tasks, then evaluate them.

imrl-sweep CONFIG [--out DIR] [--variants NAME ...] [--engine local|ray] [--ray-address ADDR] [--workers N]
           [--train-only]

CONFIG: a name in configs/sweep/ or a YAML path (:mod:`imrl_ctrl.sweep`). Every (variant, seed) is
one training task (``--engine ray``: a Ray task that asks for a GPU where the cluster has one, and
runs on CPU otherwise) writing ``OUT/VARIANT/seed-SEED`` as imrl-train does; a finished run is
kept, never redone (``--variants`` trains and evaluates only the variants named: the same
folders, so the whole sweep later keeps them). Then imrl-eval evaluates every run's policy (and the
config's ``eval.policies``) on the same engine into ``OUT/eval``, and ``OUT/sweep.json`` lists the
runs. Exit 0 when every run trained and the evaluation finished, 2 for usage/config errors (a run
that fails is reported once, with its log), 130 on Ctrl-C (finished runs are kept); otherwise
imrl-eval's exit code.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from imrl_ctrl.config import ConfigError, load_yaml, parse_model
from imrl_ctrl.engine import Engine, Resources, add_engine_args, engine_from_args, init_worker, run_tasks, session
from imrl_ctrl.sweep import (
    SweepConfig,
    SweepEvalConfig,
    TrainResult,
    TrainRun,
    check_kept_runs,
    plan_runs,
    select_variants,
    sweep_config_path,
    train_run,
)

TRAIN_RESOURCES = Resources(num_cpus=1.0, num_gpus=1.0)  # the GPU only where the cluster has one


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imrl-sweep", description="Train policy variants x seeds, then evaluate them.")
    p.add_argument("config", metavar="CONFIG", help="a name in configs/sweep/ or a YAML path")
    p.add_argument("--out", type=Path, metavar="DIR", help="output root (default: the config's out)")
    p.add_argument("--train-only", action="store_true", help="train the runs, do not evaluate them")
    p.add_argument(
        "--variants",
        nargs="+",
        metavar="NAME",
        help="only these of the config's variants (their folders as in the whole sweep, which later keeps them)",
    )
    add_engine_args(p, "training runs (and episodes)")
    return p


def eval_argv(e: SweepEvalConfig, runs: list[TrainRun], out: Path, args: argparse.Namespace) -> list[str]:
    """The imrl-eval command line of the sweep's evaluation."""
    compared = [str(r.policy) for r in runs if r.variant not in e.ablations]
    ablated = [str(r.policy) for r in runs if r.variant in e.ablations]
    argv = ["--config", e.config, "--policy", *compared, *e.policies, "--out", str(out / "eval")]
    argv += ["--ablation", *ablated] if ablated else []
    argv += ["--engine", args.engine] + (["--ray-address", args.ray_address] if args.ray_address else [])
    workers = e.workers if e.workers is not None else args.workers
    argv += (["--smoke"] if e.smoke else []) + (["--only", *e.only] if e.only else [])
    argv += (["--episodes", str(e.episodes)] if e.episodes else []) + (["--workers", str(workers)] if workers else [])
    return argv


def _train_times(folder: Path) -> dict[str, float] | None:
    """The run's ``train_times.json`` (imrl-train's stage times [s]), None when it has none."""
    try:
        times = json.loads((folder / "train_times.json").read_text())
        return {str(k): round(float(v), 1) for k, v in times.items()}
    except (OSError, ValueError, TypeError, AttributeError):
        return None


def _write_summary(out: Path, runs: list[TrainRun], trained: dict[str, TrainResult]) -> Path:
    """``OUT/sweep.json``: a row per run of this invocation, then the rows an earlier one wrote for
    runs not among them whose folders still exist (so ``--variants`` adds to the list, never
    shortens it). ``train_s``: the stage times the run folder records (however long ago it trained);
    ``trained_now_s``: this invocation's wall time for it (null: kept, or not trained now)."""
    rows = [
        {
            "variant": r.variant,
            "seed": r.seed,
            "folder": str(r.folder),
            "policy": str(r.policy),
            "finished": r.finished,
            "train_s": _train_times(r.folder),
            "trained_now_s": round(trained[r.name].seconds, 1) if r.name in trained else None,
        }
        for r in runs
    ]
    path = out / "sweep.json"
    mine = {(r.variant, r.seed) for r in runs}
    try:
        earlier = json.loads(path.read_text())["runs"]
        for r in earlier:
            other = isinstance(r, dict) and (r.get("variant"), r.get("seed")) not in mine
            if other and Path(str(r["folder"])).is_dir():
                rows.append(r)
    except (OSError, ValueError, KeyError, TypeError):
        pass  # none yet (or unreadable: rewritten from this invocation's runs)
    path.write_text(json.dumps({"runs": rows, "eval": str(out / "eval")}, indent=2) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        path = sweep_config_path(args.config)
        if not path.is_file():
            raise ConfigError(f"sweep config {path} does not exist; shipped: configs/sweep/tiny.yaml")
        cfg = parse_model(SweepConfig, load_yaml(path), str(path))
        cfg = cfg.model_copy(update={"eval": None}) if args.train_only else cfg  # no eval: no ablations to check
        cfg = select_variants(cfg, args.variants) if args.variants else cfg
        out = args.out or Path(cfg.out)
        engine: Engine = engine_from_args(args, args.workers)
        out.mkdir(parents=True, exist_ok=True)
    except ConfigError as err:
        print(f"imrl-sweep: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"imrl-sweep: error: cannot create {args.out or cfg.out}: {err.strerror}", file=sys.stderr)
        return 2
    runs = plan_runs(cfg, out)
    try:
        for w in check_kept_runs(runs):
            print(f"imrl-sweep: warning: {w}", file=sys.stderr)
    except ConfigError as err:
        print(f"imrl-sweep: error: {err}", file=sys.stderr)
        return 2
    todo = [r for r in runs if not r.finished]
    print(
        f"imrl-sweep: {len(cfg.variants)} variants x {len(cfg.seeds)} seeds = {len(runs)} runs, "
        f"{len(runs) - len(todo)} finished (kept), {len(todo)} to train; engine {engine.describe()}, out {out}"
    )
    from tqdm import tqdm

    trained: dict[str, TrainResult] = {}
    bar = tqdm(total=len(todo), desc="runs", unit="run", dynamic_ncols=True, disable=not todo)

    def on_run(res: TrainResult) -> None:
        trained[res.run.name] = res
        bar.set_postfix_str(f"last: {res.run.name} ({res.seconds:.0f} s)")
        bar.update(1)

    t0 = time.perf_counter()
    try:
        with session(engine):
            try:
                run_tasks(
                    train_run,
                    todo,
                    engine,
                    on_run,
                    initializer=init_worker,
                    resources=TRAIN_RESOURCES,
                    label=lambda r: f"run {r.name}",
                )
            finally:
                bar.close()
                summary = _write_summary(out, runs, trained)
            print(f"imrl-sweep: trained {len(trained)} runs in {time.perf_counter() - t0:.0f} s; wrote {summary}")
            if cfg.eval is None or args.train_only:
                return 0
            from imrl_ctrl.cli.eval import main as eval_main

            return eval_main(eval_argv(cfg.eval, runs, out, args))
    except KeyboardInterrupt:
        print(f"imrl-sweep: interrupted; the {len(trained)} runs trained now are kept in {out}", file=sys.stderr)
        return 130
    except ConfigError as err:
        print(f"imrl-sweep: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
