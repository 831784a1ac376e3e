"""``imrl-sweep``: train policy variants x seeds (the comparison's rows) as tasks, then evaluate them.

A sweep config (configs/sweep/*.yaml) lists ``variants`` (each an imrl-train config with ``--set``
overrides) and ``seeds``; every (variant, seed) is one run, trained by ``imrl-train`` into its own
folder ``OUT/VARIANT/seed-SEED`` (its log in ``train.log`` there), with the seed set on both stages
(``representation.optim.seed``, ``bc.optim.seed``). A run whose policy checkpoint
(``bc/policy/checkpoint.json``, written last by imrl-train; ``policy/checkpoint.json`` for a Vis
baseline's ``stage: vis``) exists is finished and never redone; a
folder without it is continued with ``imrl-train --resume``. A run folder that records other data
than its config reads now (``inputs.json``, imrl_ctrl.provenance: an earlier recording of the
demos) stops the sweep before anything trains, with the folder to move away. Then ``imrl-eval`` evaluates every
run's policy (and ``eval.policies``, e.g. the expert) into ``OUT/eval``, resumable as ever.
"""

from __future__ import annotations

import contextlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from imrl_ctrl.config import CONFIG_ROOT, YAML_SUFFIXES, ConfigError

RUN_DONE = Path("bc") / "policy" / "checkpoint.json"  # what imrl-train writes last: the run is finished
VIS_DONE = Path("policy") / "checkpoint.json"  # the same for --stage vis
SEED_KEYS = ("representation.optim.seed", "bc.optim.seed")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class VariantConfig(_Strict):
    """One policy variant: an imrl-train config (both stages) and its overrides."""

    name: str = Field(description="the variant's folder under out (letters, digits, _ . -)")
    config: str = Field(default="imrl", description="a name in configs/policy/ or a YAML path")
    set: dict[str, Any] = Field(default_factory=dict, description="imrl-train --set KEY=VALUE overrides")
    stage: Literal["all", "vis"] = Field(
        default="all", description="imrl-train --stage: all (representation, then BC) or vis (the Vis baseline)"
    )

    @field_validator("name")
    @classmethod
    def _folder_name(cls, v: str) -> str:
        if not _NAME.match(v):
            raise ValueError(f"{v!r} is not a folder name: use letters, digits, '_', '.' and '-'")
        return v


class SweepEvalConfig(_Strict):
    """The evaluation after training: ``imrl-eval`` with these options."""

    config: str = Field(default="default", description="a name in configs/eval/ or a YAML path")
    policies: list[str] = Field(default_factory=list, description="evaluated beside the runs, e.g. [expert]")
    smoke: bool = False
    only: list[str] | None = Field(default=None, description="imrl-eval --only: seen, unseen, afs")
    episodes: int | None = Field(default=None, ge=1, description="imrl-eval --episodes")
    workers: int | None = Field(default=None, ge=1, description="imrl-eval --workers")
    ablations: list[str] = Field(
        default_factory=list,
        description="variants evaluated as ablations of the first variant (imrl-eval --ablation; fig4.png)",
    )


class SweepConfig(_Strict):
    """A sweep: every variant x seed trained, then evaluated."""

    out: str = Field(default="runs/sweep", description="the output root: OUT/VARIANT/seed-SEED, OUT/eval")
    variants: list[VariantConfig] = Field(min_length=1)
    seeds: list[int] = Field(default=[0], min_length=1)
    set: dict[str, Any] = Field(default_factory=dict, description="--set overrides of every run (before a variant's)")
    eval: SweepEvalConfig | None = Field(default=SweepEvalConfig(), description="null: train only")

    @field_validator("variants")
    @classmethod
    def _unique_names(cls, v: list[VariantConfig]) -> list[VariantConfig]:
        names = [x.name for x in v]
        if len(set(names)) != len(names):
            raise ValueError(f"every variant name may appear once, got {names}")
        return v

    @model_validator(mode="after")
    def _ablations_are_variants(self) -> SweepConfig:
        names = [v.name for v in self.variants]
        stray = [a for a in (self.eval.ablations if self.eval else []) if a not in names[1:]]
        if stray:
            raise ValueError(
                f"eval.ablations {stray} are not variants after the first (the reference), which are {names[1:]}"
            )
        return self

    @field_validator("seeds")
    @classmethod
    def _unique_seeds(cls, v: list[int]) -> list[int]:
        if len(set(v)) != len(v) or min(v) < 0:
            raise ValueError(f"seeds must be distinct and non-negative, got {v}")
        return v


def sweep_config_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix in YAML_SUFFIXES or p.exists():
        return p
    return CONFIG_ROOT / "sweep" / f"{name_or_path}.yaml"


@dataclass(frozen=True)
class TrainRun:
    """One (variant, seed): the imrl-train command line it runs and the folder it writes."""

    variant: str
    seed: int
    folder: Path
    argv: tuple[str, ...]
    done: Path = RUN_DONE  # relative to folder: the policy checkpoint imrl-train writes last

    @property
    def name(self) -> str:
        return f"{self.variant}/seed-{self.seed}"

    @property
    def policy(self) -> Path:
        return self.folder / self.done.parent

    @property
    def finished(self) -> bool:
        return (self.folder / self.done).is_file()


def _set_args(pairs: dict[str, Any]) -> list[str]:
    import yaml

    out: list[str] = []
    for k, v in pairs.items():
        out += ["--set", f"{k}={yaml.safe_dump(v, default_flow_style=True).strip().removesuffix('...').strip()}"]
    return out


def select_variants(cfg: SweepConfig, names: list[str]) -> SweepConfig:
    """The sweep with only the variants ``names`` (kept in the config's order, their run folders
    unchanged, so a later full sweep keeps them) and only the selected ``eval.ablations``.
    ConfigError for a name that is no variant, or ablations selected without the reference (the
    config's first variant)."""
    known = [v.name for v in cfg.variants]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ConfigError(f"--variants {' '.join(unknown)}: no such variant; the config's are {', '.join(known)}")
    variants = [v for v in cfg.variants if v.name in names]
    if cfg.eval is None:
        return cfg.model_copy(update={"variants": variants})
    ablations = [a for a in cfg.eval.ablations if a in names]
    if ablations and known[0] not in names:
        raise ConfigError(
            f"--variants {' '.join(ablations)}: ablations of {known[0]} (the reference), which is not selected; "
            f"add {known[0]} or leave the ablations out"
        )
    return cfg.model_copy(update={"variants": variants, "eval": cfg.eval.model_copy(update={"ablations": ablations})})


def plan_runs(cfg: SweepConfig, out: Path) -> list[TrainRun]:
    """Every (variant, seed) in config order, variant-major."""
    runs = []
    for v in cfg.variants:
        for seed in cfg.seeds:
            folder = out / v.name / f"seed-{seed}"
            sets = {**cfg.set, **v.set, **dict.fromkeys(SEED_KEYS, seed)}
            if v.stage == "vis":
                runs.append(TrainRun(v.name, seed, folder, (v.config, "--stage", "vis", "--out", str(folder),
                                                             *_set_args(sets)), VIS_DONE))
            else:
                runs.append(TrainRun(v.name, seed, folder, (v.config, "--out", str(folder), *_set_args(sets))))
    return runs


def check_kept_runs(runs: list[TrainRun]) -> list[str]:
    """Before any run trains: ConfigError when a run folder that exists (finished, kept, or to be
    resumed) was trained on other data than its config reads now (imrl_ctrl.provenance), so a sweep
    never keeps results of an earlier recording beside today's. Returns a warning per run folder
    that records no inputs (trained before imrl-train wrote inputs.json)."""
    from imrl_ctrl.cli.train import run_inputs
    from imrl_ctrl.provenance import recorded_inputs, require_same_inputs

    warnings = []
    for r in runs:
        if not r.folder.is_dir():
            continue
        if recorded_inputs(r.folder) is None:
            kept = "kept as finished" if r.finished else "resumed"
            warnings.append(f"run {r.name}: {r.folder} records no inputs.json, so which data it was trained on "
                            f"cannot be told; {kept} (move it away to train it afresh)")
            continue
        require_same_inputs(r.folder, run_inputs(list(r.argv)), f"run {r.name}:")
    return warnings


@dataclass(frozen=True)
class TrainResult:
    run: TrainRun
    seconds: float


def train_run(run: TrainRun) -> TrainResult:
    """Train one run with imrl-train (in this process), its output in ``run.folder/train.log``.
    Raises ConfigError (deterministic: a task is not retried for it) when imrl-train fails."""
    import time

    from imrl_ctrl.cli.train import main as train_main

    t0 = time.perf_counter()
    run.folder.mkdir(parents=True, exist_ok=True)
    log = run.folder / "train.log"
    argv = [*run.argv, "--resume"] if (run.folder / "representation").exists() else list(run.argv)
    with log.open("a", encoding="utf-8") as f, contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
        print(f"imrl-train {' '.join(argv)}", flush=True)
        rc = train_main(argv)
    if rc != 0 or not run.finished:
        lines = [ln for ln in log.read_text(encoding="utf-8").splitlines() if "error" in ln]
        why = lines[-1].strip() if lines else "see the log"
        raise ConfigError(f"run {run.name}: imrl-train exited with {rc}: {why} (log: {log})")
    return TrainResult(run, time.perf_counter() - t0)
