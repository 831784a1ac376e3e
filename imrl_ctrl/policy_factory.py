"""Which policy a run uses: ``bundled`` (the trained IMRL policy shipped in the package, the
default), ``expert`` (the scripted demonstrator), or a policy checkpoint folder written by
``imrl-train`` (``OUT/bc/policy``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from imrl_ctrl.config import ConfigError
from imrl_ctrl.sim.expert import ScriptedExpert
from imrl_ctrl.types import JointTarget, Observation, Policy, frozen_array


class PolicySpecError(ConfigError):
    """The policy named cannot be built; the message says what to pass instead."""


class LearnedPolicy:
    """The Policy protocol over ``policies.runtime.BCRuntime``: the newest eye-in-hand frame, the
    environment frame and the measured joint positions in, the next joint target out."""

    needs_frames = True

    def __init__(self, runtime: Any, name: str) -> None:
        self.runtime = runtime
        self.name = name
        self.last_progress = 0.0

    def reset(self, *, seed: int | None = None) -> None:
        self.runtime.reset(seed=seed)

    def act(self, obs: Observation) -> JointTarget | None:
        if obs.frames is None:
            raise ValueError("the learned policy needs camera frames; the observer was built without them")
        a = self.runtime.act(obs.frames.wrist[-1], obs.frames.env, obs.q, obs.t)
        self.last_progress = a.progress
        return JointTarget(t_obs=obs.t, q=frozen_array(a.q_target, (6,)), phase="bc", done=a.done)

    @property
    def plan_info(self) -> dict[str, Any]:
        """What the run's events record about each scoop."""
        return {"scoop_point_found": self.runtime.scoop_point_found, "progress": self.last_progress}


def make_policy(spec: str, policy_hz: float, seed: int, *, sample: bool = False) -> tuple[Policy, str]:
    """The policy named by ``spec`` and a one-line description of it (printed by the commands).
    ``sample``: a learned policy samples its mixture (seeded) instead of taking the best mode's mean."""
    if spec == "expert":
        return ScriptedExpert(1.0 / policy_hz, seed), "expert (scripted demonstrator, privileged)"
    if spec != "bundled" and not Path(spec).exists():  # before importing torch: a typo fails fast
        raise PolicySpecError(
            f"policy {spec!r}: no such checkpoint folder; valid: 'bundled', 'expert' or a folder imrl-train wrote "
            "(OUT/bc/policy)"
        )
    from policies.checkpoint import CheckpointError
    from policies.runtime import BUNDLED_POLICY, load_runtime

    path = BUNDLED_POLICY if spec == "bundled" else Path(spec)
    try:
        runtime = load_runtime(path, sample=sample, seed=seed)
    except CheckpointError as err:
        raise PolicySpecError(f"policy {spec!r}: {err}") from None
    mode = "sampled" if sample else "deterministic"
    where = f"bundled ({path.name}, trained on {len(runtime.train_demos)} demos)" if spec == "bundled" else str(path)
    return LearnedPolicy(runtime, f"imrl-bc:{spec}"), f"IMRL BC policy, {where}, {mode} actions"
