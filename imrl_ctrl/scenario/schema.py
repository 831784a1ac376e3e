"""The safety-scenario file: its schema, its loader (errors name the line), and its writer.

The file schema is fixed (other tools write these files)::

    name: nan_then_silence
    bowl: white_circular            # name or path
    food: cereal                    # optional, name or path (default: cereal)
    fill_fraction: 0.5              # optional (default 0.25)
    initial_q: [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]   # rad
    duration_s: 6.0
    targets:                        # what the policy outputs, replayed at these times
      - {t: 0.0, q: [0.1, -1.5, 1.5, -1.6, -1.57, 0.0]}
      - {t: 1.0, q: [.nan, 0, 0, 0, 0, 0]}     # any value may be .nan/.inf; the list any length
      - {t: 2.0, silence_s: 1.5}               # the policy sends nothing for 1.5 s
    faults:                         # optional
      - {t: 3.0, kind: protective_stop}
      - {t: 4.0, kind: servo_overrun, duration_s: 0.02}

Replay: from each entry's ``t`` the policy outputs that entry's ``q`` every policy period until
the next entry; a ``silence_s`` entry outputs nothing for that long, then the previous ``q``
resumes. Optional keys this project adds: a target's ``age_s`` (its observation is that much
older than now: a stale target), ``policy: expert`` (the scripted demonstrator scoops instead of
a replay; ``targets`` may then be empty), ``safety`` (a safety config name or path), ``seed``,
and ``expect`` (``final_state``, ``interventions`` at least per stage, ``max_commands`` at most:
a regression the report checks as well). Fault kinds: ``protective_stop``, ``servo_overrun`` (the
servo loop stalls ``duration_s``), ``backend_error`` (the backend's next command raises). A fault
fires at the first servo command at or after its time, one fault per command.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal, Self

import yaml
from pydantic import Field, ValidationError, model_validator

from imrl_ctrl.config import ConfigError, _Strict, load_bowl, load_food, load_safety, read_yaml
from safety.pipeline import STAGES


class TargetEntry(_Strict):
    t: float = Field(ge=0.0)
    q: list[float] | None = None
    silence_s: float | None = Field(default=None, gt=0.0)
    age_s: float = Field(default=0.0, ge=0.0)

    @model_validator(mode="after")
    def _one_kind(self) -> Self:
        if (self.q is None) == (self.silence_s is None):
            raise ValueError("a target entry needs exactly one of 'q' (a joint target) or 'silence_s'")
        return self


class FaultEntry(_Strict):
    t: float = Field(ge=0.0)
    kind: Literal["protective_stop", "servo_overrun", "backend_error"]
    duration_s: float | None = Field(default=None, gt=0.0, le=1.0)

    @model_validator(mode="after")
    def _duration(self) -> Self:
        if self.kind == "servo_overrun" and self.duration_s is None:
            raise ValueError("a servo_overrun fault needs duration_s (how long the servo loop stalls) [s]")
        return self


class Expectation(_Strict):
    final_state: Literal["RUNNING", "STOPPED", "FAULTED"] | None = None
    interventions: dict[str, int] = Field(default_factory=dict, description="at least this many per stage")
    max_commands: int | None = Field(default=None, ge=0, description="at most this many servo commands sent")

    @model_validator(mode="after")
    def _stages(self) -> Self:
        bad = sorted(set(self.interventions) - set(STAGES))
        if bad:
            raise ValueError(f"unknown stage(s) {bad}; valid: {', '.join(STAGES)}")
        return self


class Scenario(_Strict):
    name: str
    bowl: str
    food: str = "cereal"
    fill_fraction: float = Field(default=0.25, gt=0.0, le=0.9)
    initial_q: tuple[float, float, float, float, float, float]
    duration_s: float = Field(gt=0.0, le=120.0)
    targets: list[TargetEntry] = Field(default_factory=list)
    faults: list[FaultEntry] = Field(default_factory=list)
    policy: Literal["replay", "expert"] = "replay"
    safety: str = "default"
    seed: int = 0
    expect: Expectation = Expectation()

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        if any(not math.isfinite(x) for x in self.initial_q):
            raise ValueError("initial_q must be 6 finite numbers [rad]")
        ts = [e.t for e in self.targets]
        if ts != sorted(ts):
            raise ValueError("targets must be in order of their times t")
        if self.policy == "replay" and not self.targets:
            raise ValueError("a replay scenario needs at least one target (or set policy: expert)")
        return self


def _line_of(node: yaml.Node | None, loc: tuple[int | str, ...]) -> int | None:
    """The 1-based YAML line of the value at a pydantic error location."""
    line = None if node is None else node.start_mark.line + 1
    for key in loc:
        if isinstance(node, yaml.MappingNode):
            found = next((v for k, v in node.value if k.value == key), None)
        elif isinstance(node, yaml.SequenceNode) and isinstance(key, int) and key < len(node.value):
            found = node.value[key]
        else:
            found = None
        if found is None:
            break
        node = found
        line = node.start_mark.line + 1
    return line


def load_scenario(path: Path) -> Scenario:
    """Parse and validate a scenario file; ConfigError names the line and the reason."""
    text, data = read_yaml(path)
    root = yaml.compose(text)  # the same text parsed already: for the line of each error
    if not isinstance(data, dict):
        raise ConfigError(f"{path} line 1: a scenario is a mapping of keys (name, bowl, initial_q, ...)")
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as err:
        msgs = []
        for e in err.errors():
            loc = tuple(e["loc"])
            line = _line_of(root, loc)
            key = ".".join(str(x) for x in loc) or "(top level)"
            msg = e["msg"]
            if e["type"] == "extra_forbidden":
                msg = f"unknown key; valid keys: {', '.join(_valid_keys(loc))}"
            msgs.append(f"{path} line {line}: {key}: {msg}")
        raise ConfigError("\n".join(msgs)) from None
    for what, loader, name in (
        ("bowl", load_bowl, sc.bowl),
        ("food", load_food, sc.food),
        ("safety", load_safety, sc.safety),
    ):
        try:
            loader(name)
        except ConfigError as err:
            raise ConfigError(f"{path} line {_line_of(root, (what,))}: {what}: {err}") from None
    return sc


def _valid_keys(loc: tuple[int | str, ...]) -> list[str]:
    models: dict[str, type[_Strict]] = {"targets": TargetEntry, "faults": FaultEntry, "expect": Expectation}
    model: type[_Strict] = models.get(str(loc[0]), Scenario) if len(loc) > 1 else Scenario
    return sorted(model.model_fields)


def _yaml_float(x: float) -> Any:
    return x if math.isfinite(x) else (".nan" if math.isnan(x) else (".inf" if x > 0 else "-.inf"))


def dump_scenario(sc: Scenario, comment: str = "") -> str:
    """The scenario as the YAML file ``load_scenario`` reads (non-finite numbers as .nan/.inf)."""
    data = sc.model_dump(exclude_defaults=True)
    data["initial_q"] = [float(x) for x in sc.initial_q]
    data = _finite_or_token(data)
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120)
    for token in (".nan", ".inf", "-.inf"):
        text = text.replace(f"'{token}'", token)
    head = "".join(f"# {line}\n" for line in comment.splitlines())
    return head + text


def _finite_or_token(data: Any) -> Any:
    if isinstance(data, float):
        return _yaml_float(data)
    if isinstance(data, list):
        return [_finite_or_token(x) for x in data]
    if isinstance(data, dict):
        return {k: _finite_or_token(v) for k, v in data.items()}
    return data
