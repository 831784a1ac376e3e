"""Write-only telemetry: one record per servo tick, plus events (interventions, phases, faults).

Control code writes, never reads. The tick buffer is bounded (``max_ticks``): past it records
are dropped and counted, never blocking the loop. ``save`` writes ``telemetry.npz`` (arrays,
one row per tick) and ``events.jsonl``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: per-tick columns: times [s], section timings [s], then 6-vectors [rad]
#: dt_wait is the time spent in the clock's sleep_until: physics stepping in sim, idle in realtime
#: dt_validate .. dt_certify: the safety stages' share of it (validate and level_ik run when a target
#: arrives); certify_samples: configurations certified this tick; mode 0 tracking, 1 braking, 2 holding;
#: dt_physics: wall time stepping the physics for this tick; segment: the committed segment's id
SCALARS = (
    "t_scheduled",
    "t_actual",
    "lateness",
    "dt_policy",
    "dt_safety",
    "dt_command",
    "dt_wait",
    "dt_validate",
    "dt_level_ik",
    "dt_timing",
    "dt_certify",
    "certify_samples",
    "mode",
    "loaded",
    "dt_physics",
    "segment",
)
VECTORS = ("q_target", "q_setpoint", "dq_setpoint", "ddq_setpoint", "q_measured", "dq_measured")


@dataclass
class SectionTimer:
    """Wall-clock duration of a code section (``with timer: ...``), for profiling only."""

    elapsed: float = 0.0
    _t0: float = 0.0

    def __enter__(self) -> SectionTimer:
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.elapsed = time.perf_counter() - self._t0


class Telemetry:
    def __init__(self, max_ticks: int = 1_000_000, chunk: int = 50_000) -> None:
        self.max_ticks = max_ticks
        self._chunk = chunk
        self._n = 0
        self.dropped = 0
        self._scalars = np.zeros((0, len(SCALARS)))
        self._vectors = np.zeros((0, len(VECTORS), 6))
        self.events: list[dict[str, Any]] = []

    @property
    def ticks(self) -> int:
        return self._n

    def tick(self, scalars: tuple[float, ...], vectors: tuple[NDArray[np.float64], ...]) -> None:
        """Record one tick: ``scalars`` in SCALARS order, ``vectors`` (each (6,)) in VECTORS order."""
        if self._n >= self.max_ticks:
            self.dropped += 1
            return
        if self._n >= self._scalars.shape[0]:
            grow = min(self._chunk, self.max_ticks - self._n)
            self._scalars = np.concatenate([self._scalars, np.zeros((grow, len(SCALARS)))])
            self._vectors = np.concatenate([self._vectors, np.zeros((grow, len(VECTORS), 6))])
        self._scalars[self._n] = scalars
        for i, v in enumerate(vectors):
            self._vectors[self._n, i] = v
        self._n += 1

    def extend(self, scalars: NDArray[np.float64], vectors: NDArray[np.float64]) -> None:
        """Record many ticks at once: ``scalars`` (n, len(SCALARS)), ``vectors`` (n, len(VECTORS), 6)."""
        n = min(scalars.shape[0], max(0, self.max_ticks - self._n))
        self.dropped += scalars.shape[0] - n
        if self._n + n > self._scalars.shape[0]:
            grow = self._n + n - self._scalars.shape[0]
            self._scalars = np.concatenate([self._scalars, np.zeros((grow, len(SCALARS)))])
            self._vectors = np.concatenate([self._vectors, np.zeros((grow, len(VECTORS), 6))])
        self._scalars[self._n : self._n + n] = scalars[:n]
        self._vectors[self._n : self._n + n] = vectors[:n]
        self._n += n

    def event(self, t: float, kind: str, **fields: Any) -> None:
        self.events.append({"t": round(float(t), 6), "kind": kind, **fields})

    def column(self, name: str) -> NDArray[np.float64]:
        """A copy of one column (for reports after the run, never for control)."""
        if name in SCALARS:
            return self._scalars[: self._n, SCALARS.index(name)].copy()
        return self._vectors[: self._n, VECTORS.index(name)].copy()

    def save(self, out_dir: Path) -> dict[str, str]:
        out_dir.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, Any] = {name: self.column(name) for name in SCALARS + VECTORS}
        arrays["dropped"] = np.array(self.dropped)
        np.savez_compressed(out_dir / "telemetry.npz", **arrays)
        with (out_dir / "events.jsonl").open("w") as f:
            for e in self.events:
                f.write(json.dumps(e, default=_jsonable) + "\n")
        return {"telemetry": "telemetry.npz", "events": "events.jsonl"}


def _jsonable(x: object) -> object:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")
