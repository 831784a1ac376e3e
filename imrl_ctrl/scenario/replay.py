"""The replay policy: a scenario's targets output at the policy rate (see ``schema``), with a log
of what it output when (the judge's own record of silences and garbage, independent of the layer)."""

from __future__ import annotations

import numpy as np

from imrl_ctrl.scenario.schema import TargetEntry
from imrl_ctrl.types import JointTarget, Observation, Policy


class ReplayPolicy:
    """Outputs the scenario's targets at the policy rate (see the module docstring)."""

    name = "replay"
    needs_frames = False

    def __init__(self, targets: list[TargetEntry], t0: float) -> None:
        self.targets = targets
        self.t0 = t0

    def reset(self, *, seed: int | None = None) -> None:
        del seed

    def act(self, obs: Observation) -> JointTarget | None:
        t = obs.t - self.t0
        current: TargetEntry | None = None
        last_q: TargetEntry | None = None
        for e in self.targets:
            if e.t > t + 1e-9:
                break
            current = e
            if e.q is not None:
                last_q = e
        if current is None:
            return None
        if current.silence_s is not None and t < current.t + current.silence_s:
            return None
        if last_q is None or last_q.q is None:
            return None
        return JointTarget(t_obs=obs.t - last_q.age_s, q=np.asarray(last_q.q, dtype=np.float64), phase="replay")


class OutputLog:
    """Wraps a policy and records, per call, the time and whether its output was usable: a finite
    6-vector observed at most ``max_age_s`` ago. ``None``, non-finite, wrong-length and stale
    outputs are not. The silence invariants read this log, not the layer's watchdog."""

    def __init__(self, policy: Policy, max_age_s: float) -> None:
        self.policy = policy
        self.max_age_s = max_age_s
        self.name = policy.name
        self.needs_frames = policy.needs_frames
        self.calls: list[tuple[float, bool]] = []

    def reset(self, *, seed: int | None = None) -> None:
        self.policy.reset(seed=seed)

    def act(self, obs: Observation) -> JointTarget | None:
        out = self.policy.act(obs)
        usable = False
        if out is not None:
            q = np.asarray(out.q, dtype=np.float64).ravel()
            usable = q.shape == (6,) and bool(np.all(np.isfinite(q))) and obs.t - out.t_obs <= self.max_age_s + 1e-9
        self.calls.append((obs.t, usable))
        return out

    def longest_gap(self, t_end: float) -> tuple[float, float]:
        """(start, length) [s] of the longest stretch without a usable output, up to ``t_end``."""
        best = (0.0, 0.0)
        last_usable: float | None = None
        start = self.calls[0][0] if self.calls else t_end
        for t, usable in [*self.calls, (t_end, True)]:
            if usable:
                gap_start = start if last_usable is None else last_usable
                if t - gap_start > best[1]:
                    best = (gap_start, t - gap_start)
                last_usable = t
        return best
