"""The closed-loop evaluation matrix of ``imrl-eval``: every policy on the same seeded episodes.

Conditions: every (bowl, food) of ``seen`` and of ``unseen`` (the cross products), each evaluated
on ``episodes`` independent one-scoop episodes from a fresh bowl, and the AFS condition: ``runs``
runs of ``scoops`` sequential scoops from one bowl, no refill (the paper's AFS). Every policy runs
every episode on the same seed (a paired comparison).

Seeds: episode (or AFS run) i of a condition has the seed (scene and policy)
``seed * 1_000_000_000 + (zlib.crc32(KEY) % 100_000) * 10_000 + i``, with KEY the UTF-8 bytes of
``"BOWL|FOOD"`` (seen, unseen) or ``"afs|BOWL|FOOD"`` (AFS runs), names as written in the config.
It depends on nothing else: an episode keeps its seed whichever conditions are enabled.

Records: each finished episode is one JSON line of ``OUT/episodes.jsonl``, appended and flushed
at once (:mod:`imrl_ctrl.eval_store`). A scoop that an episode never ran (the executor stopped
early) counts as a failure: not a success, counted in SFR, nothing scooped.
"""

from __future__ import annotations

import sys
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from imrl_ctrl.config import (
    BowlConfig,
    ConfigError,
    FoodConfig,
    RobotConfig,
    RunConfig,
    load_bowl,
    load_food,
    load_robot,
    load_run,
    safety_json,
)
from imrl_ctrl.engine import Engine, in_worker, init_worker, run_tasks
from imrl_ctrl.eval_store import EpisodeRecord, Group, RecordKey, digest
from imrl_ctrl.types import Policy

GROUPS: tuple[Group, ...] = ("seen", "unseen", "afs")
MAX_EPISODES = 10_000  # episode indices must stay below the seed formula's 10_000 slot
SEED_FORMULA = "seed * 1_000_000_000 + (zlib.crc32(KEY) % 100_000) * 10_000 + i, KEY = 'BOWL|FOOD' or 'afs|BOWL|FOOD'"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _unique(v: list[str]) -> list[str]:
    if len(set(v)) != len(v):
        raise ValueError(f"every entry may appear once, got {v}")
    return v


class ConditionSetConfig(_Strict):
    """``seen:`` or ``unseen:``: every bowl x food, ``episodes`` one-scoop episodes each."""

    bowls: list[str] = Field(min_length=1, description="names in configs/bowls/ or YAML paths")
    foods: list[str] = Field(min_length=1, description="names in configs/foods/ or YAML paths")
    episodes: int = Field(ge=1, le=MAX_EPISODES, description="independent one-scoop episodes per condition")

    _unique_names = field_validator("bowls", "foods")(_unique)


class AfsConfig(_Strict):
    """``afs:``: ``runs`` runs of ``scoops`` sequential scoops from one bowl, no refill."""

    bowl: str = "white_circular"
    food: str = "cereal"
    scoops: int = Field(default=10, ge=1, le=1000)
    runs: int = Field(default=1, ge=1, le=MAX_EPISODES)


class EvalConfig(_Strict):
    """The evaluation matrix (configs/eval/*.yaml). A missing or null group is not evaluated."""

    policies: list[str] = Field(default=["bundled", "expert"], min_length=1, description="specs for make_policy")
    run: str = Field(default="default", description="the run config (configs/run/): physics, rates, metrics")
    safety: str = Field(default="default", description="a name in configs/safety/, a YAML path, or 'off'")
    fill_fraction: float = Field(default=0.5, gt=0.0, le=0.9)
    seed: int = Field(default=0, ge=0, le=1_000_000)
    workers: int = Field(default=2, ge=1, le=64, description="processes; results do not depend on it")
    seen: ConditionSetConfig | None = None
    unseen: ConditionSetConfig | None = None
    afs: AfsConfig | None = None
    ablations: list[str] = Field(
        default=[],
        description="specs among policies that ablate the first one: fig4.png draws them in its ablation panel "
        "and the other policies as baselines",
    )

    amount_bars_pct: list[float] = Field(
        default=[0.5, 1.0, 2.0],
        min_length=1,
        description="success bars in % of the bowl's volume for eval.md's 'SUR at amount bars' table and "
        "amounts.png (reported from the records; the episodes' own bar, min_amount_particles, is unchanged)",
    )

    _unique_policies = field_validator("policies", "ablations")(_unique)

    @field_validator("amount_bars_pct")
    @classmethod
    def _bars_in_range(cls, v: list[float]) -> list[float]:
        bad = [b for b in v if not 0.0 < b <= 100.0]
        if bad:
            raise ValueError(f"each bar is a % of the bowl's volume in (0, 100], got {bad}")
        if len(set(v)) < len(v):
            raise ValueError(f"bars repeat: {v}")
        return sorted(v)

    @model_validator(mode="after")
    def _check_groups(self) -> EvalConfig:
        if self.seen is None and self.unseen is None and self.afs is None:
            raise ValueError("nothing to evaluate: give at least one of seen, unseen, afs")
        if self.seen is not None and self.unseen is not None:
            both = {(b, f) for b in self.seen.bowls for f in self.seen.foods} & {
                (b, f) for b in self.unseen.bowls for f in self.unseen.foods
            }
            if both:
                pairs = ", ".join(f"{b} x {f}" for b, f in sorted(both))
                raise ValueError(f"a condition cannot be both seen and unseen: {pairs}")
        stray = [a for a in self.ablations if a not in self.policies[1:]]
        if stray:
            raise ValueError(
                f"ablations {stray} are not among the policies after the first ({self.policies}): an ablation is "
                "compared with the first policy, so list it in policies too (imrl-eval --ablation SPEC does both)"
            )
        return self


def episode_seed(seed: int, bowl: str, food: str, index: int, *, afs: bool = False) -> int:
    """The seed of episode (AFS run) ``index`` of condition (bowl, food); see the module docstring."""
    if not 0 <= index < MAX_EPISODES:
        raise ValueError(f"episode index must lie in [0, {MAX_EPISODES}), got {index}")
    key = f"afs|{bowl}|{food}" if afs else f"{bowl}|{food}"
    return seed * 1_000_000_000 + (zlib.crc32(key.encode()) % 100_000) * 10_000 + index


@dataclass(frozen=True)
class Condition:
    """One cell row of the matrix: a bowl x food of a group, ``episodes`` episodes of ``scoops`` scoops."""

    group: Group
    bowl: str
    food: str
    episodes: int  # episodes (seen, unseen) or runs (afs)
    scoops: int  # sequential scoops per episode: 1, or the AFS run's N

    @property
    def key(self) -> str:
        return f"{self.group}/{self.bowl}/{self.food}"


def conditions(cfg: EvalConfig) -> list[Condition]:
    """The matrix's conditions in report order: seen, unseen (bowl-major), then AFS."""
    out: list[Condition] = []
    sets: tuple[tuple[Group, ConditionSetConfig | None], ...] = (("seen", cfg.seen), ("unseen", cfg.unseen))
    for group, cs in sets:
        if cs is not None:
            out += [Condition(group, b, f, cs.episodes, 1) for b in cs.bowls for f in cs.foods]
    if cfg.afs is not None:
        out.append(Condition("afs", cfg.afs.bowl, cfg.afs.food, cfg.afs.runs, cfg.afs.scoops))
    return out


@dataclass(frozen=True)
class Task:
    """Episode ``index`` of ``condition`` for the policy ``policy`` (a make_policy spec)."""

    condition: Condition
    index: int
    seed: int
    policy: str

    @property
    def key(self) -> RecordKey:
        """What identifies the episode in episodes.jsonl (with the config id)."""
        c = self.condition
        return (c.group, c.bowl, c.food, self.index, c.scoops, self.policy)


def plan(cfg: EvalConfig) -> list[Task]:
    """Every episode of every policy, in report order (condition, policy, episode)."""
    tasks: list[Task] = []
    for c in conditions(cfg):
        for spec in cfg.policies:
            for i in range(c.episodes):
                tasks.append(Task(c, i, episode_seed(cfg.seed, c.bowl, c.food, i, afs=c.group == "afs"), spec))
    return tasks


def run_order(jobs: Iterable[Job]) -> list[Job]:
    """The order episodes start in: episode 0 of every condition x policy first (so a run cut short
    is balanced), the long AFS runs first within an index (so the workers finish together)."""
    indexed = list(enumerate(jobs))
    indexed.sort(key=lambda it: (it[1].task.index, -it[1].task.condition.scoops, it[0]))
    return [j for _, j in indexed]


@dataclass(frozen=True)
class Job:
    """What a worker needs to run one task: everything resolved in the main process."""

    task: Task
    run: RunConfig  # the episode's run config (bowl, food, fill, scoops, seed, safety set)
    bowl: BowlConfig
    food: FoodConfig
    robot: RobotConfig
    policy_desc: str
    config_id: str
    scene_id: str


@dataclass(frozen=True)
class Matrix:
    """The resolved matrix: its conditions, the policies (spec, description) and one job per episode."""

    cfg: EvalConfig
    conditions: list[Condition]
    policies: list[tuple[str, str]]
    jobs: list[Job]  # report order (see run_order for the order they start in)
    config_id: str

    @property
    def specs(self) -> list[str]:
        return [s for s, _ in self.policies]


def prepare(cfg: EvalConfig) -> Matrix:
    """Resolve every config the matrix names and build each policy once (to check its spec and get
    its description; they are reused when episodes run in this process). ConfigError (a
    PolicySpecError for a bad policy spec) names what is wrong, before any episode runs."""
    from imrl_ctrl.policy_factory import make_policy

    base = load_run(cfg.run, {"safety": cfg.safety, "fill_fraction": cfg.fill_fraction, "realtime": False})
    robot = load_robot(base.robot)
    safety = safety_json(cfg.safety)
    conds = conditions(cfg)
    bowls: dict[str, BowlConfig] = {}
    foods: dict[str, FoodConfig] = {}
    for c in conds:
        plural = "" if c.group == "afs" else "s"  # the field: afs.bowl, seen.bowls, ...
        try:
            bowls.setdefault(c.bowl, load_bowl(c.bowl))
        except ConfigError as err:
            raise ConfigError(f"{c.group}.bowl{plural}: {err}") from None
        try:
            foods.setdefault(c.food, load_food(c.food))
        except ConfigError as err:
            raise ConfigError(f"{c.group}.food{plural}: {err}") from None
    policies: list[tuple[str, str]] = []
    hz = base.executor.policy_hz
    for spec in cfg.policies:
        policy, desc = make_policy(spec, hz, cfg.seed)
        cache_policy(spec, hz, policy)
        policies.append((spec, desc))
    run_fixed = base.model_dump(mode="json", exclude={"policy", "bowl", "food", "scoops", "seed"})
    config_id = digest({"run": run_fixed, "robot": robot.model_dump(mode="json"), "safety": safety, "seed": cfg.seed})
    descs = dict(policies)
    jobs = []
    base_dump = base.model_dump()
    for t in plan(cfg):
        c = t.condition
        bowl, food = bowls[c.bowl], foods[c.food]
        run = RunConfig.model_validate(
            {**base_dump, "policy": t.policy, "bowl": c.bowl, "food": c.food, "scoops": c.scoops, "seed": t.seed}
        )
        scene = digest({"bowl": bowl.model_dump(mode="json"), "food": food.model_dump(mode="json")})
        jobs.append(Job(t, run, bowl, food, robot, descs[t.policy], config_id, scene))
    return Matrix(cfg, conds, policies, jobs, config_id)


# --- running episodes (in this process or in worker processes: imrl_ctrl.engine) ----------------------

_POLICIES: dict[tuple[str, float], Policy] = {}  # this process's policies, by (spec, policy_hz)


def cache_policy(spec: str, policy_hz: float, policy: Policy) -> None:
    """Reuse ``policy`` for ``spec`` in this process (the main process's validated instances)."""
    _POLICIES[(spec, policy_hz)] = policy


def _policy(spec: str, policy_hz: float, seed: int) -> Policy:
    """This process's policy for ``spec``, built once. The executor reseeds it per scoop."""
    key = (spec, policy_hz)
    if key not in _POLICIES:
        from imrl_ctrl.policy_factory import make_policy

        _POLICIES[key] = make_policy(spec, policy_hz, seed)[0]
        if in_worker() and "torch" in sys.modules:  # one thread per worker process: they share the cores
            sys.modules["torch"].set_num_threads(1)
    return _POLICIES[key]


def run_episode(job: Job) -> EpisodeRecord:
    """Run one episode (``job.run.scoops`` scoops from a fresh bowl, no images) and record it."""
    from imrl_ctrl.episode import run_scoops
    from imrl_ctrl.sim.scene import bowl_origin
    from imrl_ctrl.telemetry import Telemetry
    from imrl_ctrl.trajectories import tip_path_mm

    policy = _policy(job.task.policy, job.run.executor.policy_hz, job.run.seed)
    tel = Telemetry()
    res = run_scoops(job.run, job.bowl, job.food, job.robot, policy, tel, frames=False)
    ex = job.run.executor
    every = max(1, round(ex.servo_hz / ex.policy_hz))  # a tip-path point per policy step
    act = res.loop.get("policy_act_ms", {})
    t, c = job.task, job.task.condition
    return EpisodeRecord(
        config_id=job.config_id,
        scene_id=job.scene_id,
        group=c.group,
        bowl=c.bowl,
        food=c.food,
        policy=t.policy,
        policy_desc=job.policy_desc,
        episode=t.index,
        seed=t.seed,
        planned_scoops=c.scoops,
        scoops=tuple(res.scoops),
        metrics=res.metrics,
        executor_state=res.executor_state,
        fault=res.fault,
        interventions={str(k): int(v) for k, v in res.loop.get("interventions", {}).items()},
        watchdog={str(k): int(v) for k, v in res.loop.get("watchdog", {}).items()},
        act_ms_p50=act.get("p50"),
        act_ms_p99=act.get("p99"),
        wall_seconds=res.wall_seconds,
        sim_seconds=res.sim_seconds,
        tip_path_mm=tip_path_mm(tel.column("q_measured"), bowl_origin(job.run.sim), every),
    )


def run_jobs(jobs: list[Job], engine: Engine, on_record: Callable[[EpisodeRecord], None]) -> None:
    """Run ``jobs`` on ``engine`` and hand each record to ``on_record`` as it finishes (in finishing
    order; :func:`imrl_ctrl.engine.run_tasks`). The local engine with 1 worker runs in this process."""
    run_tasks(run_episode, jobs, engine, on_record, initializer=init_worker, label=_job_label)


def _job_label(job: Job) -> str:
    t, c = job.task, job.task.condition
    return f"episode {c.key} #{t.index} of policy {t.policy}"
