"""``OUT/episodes.jsonl`` of ``imrl-eval``: one JSON line per finished episode, appended and flushed
as soon as the episode finishes, so nothing finished is lost to a crash or Ctrl-C.

A record is identified by (group, bowl, food, episode index, scoops per episode, policy spec) and
carries two fingerprints: ``config_id`` (seed, fill fraction, the resolved run, robot and safety
settings) and ``scene_id`` (the resolved bowl and food configs). Rerunning into the same folder
reuses every record of the matrix whose fingerprints and policy description still match; one
that does not match is an error (the fix: another ``--out``). Records outside the matrix (e.g.
from a larger ``--episodes``) are kept in the file and left out of the tables.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

from imrl_ctrl.config import ConfigError
from imrl_ctrl.sim.metrics import RunMetrics, ScoopResult

EPISODES_FILE = "episodes.jsonl"
Group = Literal["seen", "unseen", "afs"]
GROUP_TITLES: dict[str, str] = {"seen": "seen", "unseen": "unseen", "afs": "AFS"}  # as the reports name them
RecordKey = tuple[str, str, str, int, int, str]  # group, bowl, food, episode, scoops per episode, policy spec


class StoreError(ConfigError):
    """An output folder that cannot be resumed; the message says why and to use another --out."""


def digest(obj: Any) -> str:
    """A short stable fingerprint of JSON-able data (16 hex digits of its sha256)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class EpisodeRecord:
    """One finished episode of one policy: its scoops, metrics and loop statistics."""

    config_id: str
    scene_id: str
    group: Group
    bowl: str
    food: str
    policy: str  # the make_policy spec
    policy_desc: str
    episode: int
    seed: int
    planned_scoops: int
    scoops: tuple[ScoopResult, ...]
    metrics: RunMetrics | None  # None when no scoop ran
    executor_state: str
    fault: str | None
    interventions: dict[str, int]  # safety-layer interventions by stage
    watchdog: dict[str, int]
    act_ms_p50: float | None  # policy act() wall time [ms]
    act_ms_p99: float | None
    wall_seconds: float
    sim_seconds: float
    # the spoon tip (x, y, z) [mm] in the bowl frame at the policy rate, from the measured joints
    # (imrl_ctrl/trajectories.py); empty in records written before it was kept
    tip_path_mm: tuple[tuple[float, float, float], ...] = ()

    @property
    def key(self) -> RecordKey:
        return (self.group, self.bowl, self.food, self.episode, self.planned_scoops, self.policy)

    def to_json(self) -> dict[str, Any]:
        return {
            "condition": f"{self.group}/{self.bowl}/{self.food}",
            **{k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("scoops", "metrics")},
            "scoops": [s.as_dict() for s in self.scoops],
            "metrics": self.metrics.as_dict() if self.metrics is not None else None,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> EpisodeRecord:
        """The record of a JSON line; KeyError/TypeError/ValueError when it is not one."""
        fields = {k: d[k] for k in cls.__dataclass_fields__ if k not in ("scoops", "metrics", "tip_path_mm")}
        if fields["group"] not in ("seen", "unseen", "afs"):
            raise ValueError(f"unknown group {fields['group']!r}")
        return cls(
            **fields,
            scoops=tuple(ScoopResult(**s) for s in d["scoops"]),
            metrics=RunMetrics(**d["metrics"]) if d["metrics"] is not None else None,
            tip_path_mm=tuple(tuple(p) for p in d.get("tip_path_mm", ())),
        )


def read_records(path: Path) -> tuple[list[EpisodeRecord], bool]:
    """The records in ``path`` (none if it does not exist) and whether a torn last line (an
    interrupted write) was dropped; the file is then cut back to its last complete line."""
    if not path.exists():
        return [], False
    raw = path.read_bytes()
    torn = bool(raw) and not raw.endswith(b"\n")
    if torn:
        raw = raw[: raw.rfind(b"\n") + 1]
        path.write_bytes(raw)
    records = []
    for n, line in enumerate(raw.decode("utf-8", errors="replace").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            records.append(EpisodeRecord.from_json(json.loads(line)))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise StoreError(
                f"{path} line {n} is not an imrl-eval episode record ({type(err).__name__}: {err}); use another --out"
            ) from None
    return records, torn


def reusable(
    records: list[EpisodeRecord],
    wanted: dict[RecordKey, tuple[str, str]],
    config_id: str,
    path: Path,
) -> tuple[dict[RecordKey, EpisodeRecord], int]:
    """The records of the matrix that can be reused, and how many records lie outside it.

    ``wanted``: every key of the matrix -> (scene_id, policy description) it must have. Raises
    StoreError for a record of another config, scene or policy: those results are not comparable.
    """
    reused: dict[RecordKey, EpisodeRecord] = {}
    outside = 0
    for r in records:
        if r.config_id != config_id:
            raise StoreError(
                f"{path} holds episodes of a different config (seed, fill_fraction, or the run, robot or safety "
                "settings differ); use another --out (or the config recorded in its eval.json)"
            )
        if r.key not in wanted:
            outside += 1
            continue
        scene, desc = wanted[r.key]
        if r.scene_id != scene:
            raise StoreError(
                f"{path}: the bowl {r.bowl!r} or food {r.food!r} config changed since its episodes were recorded; "
                "use another --out"
            )
        if r.policy_desc != desc:
            raise StoreError(
                f"{path}: policy {r.policy!r} is now {desc!r}, its episodes were recorded with {r.policy_desc!r}; "
                "use another --out"
            )
        reused.setdefault(r.key, r)
    return reused, outside


def planned_scoops(r: EpisodeRecord) -> Iterator[tuple[tuple[Any, ...], ScoopResult | None]]:
    """Each scoop the episode planned, with the key that pairs it across policies (bowl, food, scoops
    per episode, episode, seed, scoop index: the same scene for every policy of a group) and its
    result (None: the episode never ran it)."""
    for j in range(r.planned_scoops):
        yield (r.bowl, r.food, r.planned_scoops, r.episode, r.seed, j), (r.scoops[j] if j < len(r.scoops) else None)


class EpisodeLog:
    """Appends records to episodes.jsonl, one flushed line each."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._f = path.open("a", encoding="utf-8")

    def append(self, record: EpisodeRecord) -> None:
        self._f.write(json.dumps(record.to_json()) + "\n")
        self._f.flush()

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> EpisodeLog:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
