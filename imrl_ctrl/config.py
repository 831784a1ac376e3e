"""Pydantic models of every config file, and the loader that resolves names to files.

Every model forbids unknown keys: a typo is an error that names the key and the valid ones.
YAML files are data only (no code, no ``_target_``). Variants are a ``kind:`` field.
"""

from __future__ import annotations

import builtins
import math
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

CONFIG_ROOT = Path(__file__).resolve().parent.parent / "configs"

Rgba = tuple[float, float, float, float]
Property = Literal["granular", "liquid", "semi_solid", "mixture"]


class ConfigError(ValueError):
    """A config file or argument is wrong; the message says what and how to fix it."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _check_rgba(v: Rgba) -> Rgba:
    if not all(0.0 <= c <= 1.0 for c in v):
        raise ValueError(f"every RGBA component must lie in [0, 1], got {v}")
    return v


class BowlConfig(_Strict):
    """A bowl (``configs/bowls/NAME.yaml``). Field names are fixed: other tools write them.

    For ``square``, ``inner_diameter_m`` is the inner side length. ``color_rgba`` alpha < 1 is
    a transparent bowl.
    """

    name: str
    shape: Literal["circular", "square"]
    inner_diameter_m: float = Field(gt=0.04, lt=0.40)
    depth_m: float = Field(gt=0.01, lt=0.20)
    wall_thickness_m: float = Field(gt=0.001, lt=0.03)
    color_rgba: Rgba

    @field_validator("color_rgba")
    @classmethod
    def _rgba_in_range(cls, v: Rgba) -> Rgba:
        return _check_rgba(v)

    @property
    def inner_radius_m(self) -> float:
        """Inner radius (circular) or inner half side (square) [m]."""
        return self.inner_diameter_m / 2.0

    @property
    def volume_m3(self) -> float:
        """Inner volume up to the rim [m^3] (flat bottom, straight walls)."""
        if self.shape == "circular":
            return math.pi * self.inner_radius_m**2 * self.depth_m
        return self.inner_diameter_m**2 * self.depth_m


class SolidPhase(_Strict):
    """Solid pieces of a mixture (e.g. vegetables in a soup)."""

    fraction: float = Field(gt=0.0, lt=1.0, description="share of the particles that are solid")
    particle_radius_m: float = Field(gt=0.002, lt=0.02)
    color_rgba: Rgba = (0.85, 0.55, 0.2, 1.0)
    density_kg_m3: float = Field(default=1100.0, gt=0)
    friction: float = Field(default=0.8, ge=0)

    @field_validator("color_rgba")
    @classmethod
    def _rgba_in_range(cls, v: Rgba) -> Rgba:
        return _check_rgba(v)


# Defaults per physical property; each is documented in configs/foods/README.md.
_FRICTION_DEFAULT: dict[str, float] = {
    "granular": 0.8,  # dry cereal / beans on ceramic: mu ~ 0.5-1.0
    "liquid": 0.0,  # frictionless spheres stand in for an inviscid liquid
    "semi_solid": 0.6,
    "mixture": 0.0,  # the liquid phase; solids carry their own friction
}
_COHESION_DEFAULT: dict[str, float] = {
    "granular": 0.0,
    "liquid": 0.0,
    "semi_solid": 1.0,  # cohesive particles: MuJoCo soft bodies could not be scooped
    "mixture": 0.0,
}
_DENSITY_DEFAULT: dict[str, float] = {
    "granular": 600.0,
    "liquid": 1000.0,
    "semi_solid": 1050.0,
    "mixture": 1000.0,
}


class FoodConfig(_Strict):
    """A food (``configs/foods/NAME.yaml``), simulated as particles with 3 slide joints.

    Only ``name``, ``food_type``, ``property``, ``color_rgba`` and ``particle_radius_m`` are
    required; every physics field has a default (``None`` = the default for the property).
    """

    name: str
    food_type: str
    property: Property
    color_rgba: Rgba
    particle_radius_m: float = Field(gt=0.002, lt=0.02)
    density_kg_m3: float | None = Field(default=None, gt=0)
    friction: float | None = Field(default=None, ge=0, le=3.0)
    cohesion: float | None = Field(
        default=None,
        ge=0,
        description="attraction between neighbouring particles, in multiples of a particle's weight",
    )
    cohesion_range: float = Field(
        default=1.3, gt=1.0, le=3.0, description="centre distance, in particle diameters, within which cohesion acts"
    )
    restitution_damping: float = Field(default=1.0, gt=0, description="MuJoCo solref damping ratio")
    joint_damping: float = Field(default=0.0, ge=0, description="viscous damping per slide joint [N s/m]")
    solids: SolidPhase | None = None
    empty: bool = Field(default=False, description="no particles: the arm and the bowl alone (configs/foods/none.yaml)")

    @field_validator("color_rgba")
    @classmethod
    def _rgba_in_range(cls, v: Rgba) -> Rgba:
        return _check_rgba(v)

    @model_validator(mode="after")
    def _mixture_has_solids(self) -> FoodConfig:
        if self.property == "mixture" and self.solids is None:
            raise ValueError("a food with property 'mixture' needs a 'solids:' section (fraction, particle_radius_m)")
        if self.property != "mixture" and self.solids is not None:
            raise ValueError(f"'solids:' is only for property 'mixture', not {self.property!r}")
        return self

    @builtins.property  # the field "property" shadows the builtin in this class body
    def friction_resolved(self) -> float:
        return _FRICTION_DEFAULT[self.property] if self.friction is None else self.friction

    @builtins.property  # the field "property" shadows the builtin in this class body
    def cohesion_resolved(self) -> float:
        return _COHESION_DEFAULT[self.property] if self.cohesion is None else self.cohesion

    @builtins.property  # the field "property" shadows the builtin in this class body
    def density_resolved(self) -> float:
        return _DENSITY_DEFAULT[self.property] if self.density_kg_m3 is None else self.density_kg_m3


class MetricsConfig(_Strict):
    """Thresholds that turn a scoop into success / spillage / collision (configs/run/*.yaml)."""

    min_amount_particles: int = Field(
        default=2, ge=1, description="fewest particles resting in the spoon for a scoop to count as success"
    )
    spill_min_particles: int = Field(
        default=1,
        ge=1,
        description="particles that newly left the bowl (and are not in the spoon) to count as spillage",
    )
    spoon_bowl_force_n: float = Field(
        default=15.0, gt=0, description="spoon-bowl normal force above which the scoop counts as a collision"
    )
    hold_s: float = Field(default=1.0, gt=0, description="hold after the lift before the spoon is read [s]")


class SimConfig(_Strict):
    """Physics settings (configs/run/*.yaml ``sim:``). Defaults from the measured facts in DESIGN.md."""

    physics_dt_s: float = Field(default=0.004, gt=0, le=0.01)
    settle_s: float = Field(default=0.4, ge=0, description="food settles this long before the first scoop [s]")
    render_size_px: int = Field(default=128, ge=32, le=1024)
    bowl_position_m: tuple[float, float] = (0.15, -0.30)
    table_height_m: float = Field(default=0.0, description="table top z in the UR base frame [m]")


class ExecutorConfig(_Strict):
    servo_hz: float = Field(default=500.0, gt=0, le=2000, description="UR e-Series servo rate")
    policy_hz: float = Field(default=10.0, gt=0, le=100)
    # realtime runs (imrl_ctrl/realtime.py): a new segment takes over this long after its target was
    # made, so planning and certification (p99 <= 30 ms) finish before it is due; a later one is refused.
    # The lead grows to 1.5x the slowest recent plan when planning is slower (a loaded machine), up to 0.25 s
    switch_lead_s: float = Field(default=0.04, gt=0.0, le=0.5)
    servo_cpu: int | None = Field(default=-1, description="CPU for the servo process (-1: the last; null: any)")
    servo_fifo_priority: int = Field(default=50, ge=0, le=99, description="SCHED_FIFO priority asked for (0: none)")
    snapshot_hz: float = Field(default=50.0, gt=0, le=500, description="simulation snapshots for the policy side")
    servo_spin_s: float = Field(
        default=0.0003, ge=0.0, le=0.01, description="the servo clock busy-waits this long before each deadline"
    )


Vec6 = tuple[float, float, float, float, float, float]


class SafetyLimitsConfig(_Strict):
    position_margin_rad: float = Field(default=0.1, ge=0.0, le=1.0)
    velocity_scale: float = Field(default=0.5, gt=0.0, le=1.0)
    acceleration_max_rad_s2: Vec6 = (8.0, 8.0, 8.0, 16.0, 16.0, 16.0)
    jerk_max_rad_s3: Vec6 = (400.0, 400.0, 400.0, 800.0, 800.0, 800.0)

    @field_validator("acceleration_max_rad_s2", "jerk_max_rad_s3")
    @classmethod
    def _positive(cls, v: Vec6) -> Vec6:
        if any(not (math.isfinite(x) and x > 0) for x in v):
            raise ValueError("every entry must be a positive number")
        return v


class ValidationConfig(_Strict):
    max_target_age_s: float = Field(default=0.3, gt=0, description="older targets are rejected [s]")


class WorkspaceConfig(_Strict):
    half_extent_xy_m: tuple[float, float] = Field(default=(0.25, 0.25), description="around the bowl origin [m]")
    z_min_m: float = Field(default=0.0, description="above the table top [m]")
    z_max_m: float = Field(default=0.45, gt=0.0, description="above the table top [m]")

    @model_validator(mode="after")
    def _ordered(self) -> WorkspaceConfig:
        if self.z_min_m >= self.z_max_m or min(self.half_extent_xy_m) <= 0:
            raise ValueError("workspace: z_min_m must be below z_max_m and half extents positive")
        return self


class CarryConfig(_Strict):
    carry_zone_height_m: float = Field(default=0.02, ge=0.0)
    tilt_max_deg: float = Field(default=15.0, gt=0.0, lt=90.0)
    projection_lead_m: float = Field(default=0.02, ge=0.0)


class MarginsConfig(_Strict):
    spoon_m: float = Field(default=0.001, ge=0.0, le=0.02, description="the measured spoon keeps this [m]")
    arm_m: float = Field(default=0.02, ge=0.0, le=0.1, description="the measured arm links keep this [m]")
    tracking_envelope_m: float = Field(
        default=0.0015,
        ge=0.0,
        le=0.02,
        description="how far the measured robot may stray from its setpoints [m]: certified on top of the margins",
    )

    def certified_m(self) -> tuple[float, float]:
        """(spoon, arm) clearances the layer certifies on the setpoints: margin plus tracking envelope [m]."""
        return self.spoon_m + self.tracking_envelope_m, self.arm_m + self.tracking_envelope_m


class LevelIKConfig(_Strict):
    solver: Literal["daqp", "osqp"] = "daqp"
    aim_below_bound_deg: float = Field(default=4.0, ge=0.0, description="the projection aims this far below the bound")
    max_iterations: int = Field(default=8, ge=1, le=100)
    position_tolerance_m: float = Field(default=0.002, gt=0.0)


class CertificationConfig(_Strict):
    sample_spacing_m: float = Field(default=0.002, gt=0.0, le=0.02)
    max_samples: int = Field(default=32, ge=2, le=10_000)
    horizon_s: float = Field(default=0.2, gt=0.0, le=2.0, description="planned and certified ahead per target")
    checkpoint_s: float = Field(default=0.02, gt=0.0, le=0.02, description="stops certified at most this far apart")


class WatchdogConfig(_Strict):
    hold_after_s: float = Field(default=0.3, gt=0.0)
    stop_after_s: float = Field(default=1.0, gt=0.0)
    late_tick_fault_count: int = Field(default=50, ge=1, description="missed deadlines in a row that fault the run")
    tracking_fault_rad: float = Field(
        default=0.25,
        gt=0.0,
        le=1.0,
        description="a measured joint this far from the last setpoint: stop, FAULTED (off the certified path) [rad]",
    )

    @model_validator(mode="after")
    def _ordered(self) -> WatchdogConfig:
        if self.stop_after_s <= self.hold_after_s:
            raise ValueError("watchdog: stop_after_s must be longer than hold_after_s")
        return self


class SafetyConfig(_Strict):
    """The safety layer (configs/safety/*.yaml); see configs/safety/default.yaml for the sources."""

    limits: SafetyLimitsConfig = SafetyLimitsConfig()
    validation: ValidationConfig = ValidationConfig()
    workspace: WorkspaceConfig = WorkspaceConfig()
    carry: CarryConfig = CarryConfig()
    margins: MarginsConfig = MarginsConfig()
    level_ik: LevelIKConfig = LevelIKConfig()
    certification: CertificationConfig = CertificationConfig()
    watchdog: WatchdogConfig = WatchdogConfig()


class RtdeConfig(_Strict):
    """A UR robot over RTDE (configs/rtde/*.yaml): where it is and how servoJ is streamed."""

    host: str = Field(default="127.0.0.1", description="the controller's address (imrl-ursim: 127.0.0.K)")
    servo_hz: Literal[500, 125] = Field(default=500, description="500 on e-Series, 125 on CB3")
    lookahead_s: float = Field(default=0.03, ge=0.03, le=0.2, description="servoJ lookahead time [s]")
    gain: float = Field(default=2000.0, ge=100.0, le=2000.0, description="servoJ proportional gain")
    start_tolerance_rad: float = Field(
        default=0.05, gt=0.0, le=0.5, description="the robot must start this close to the start pose [rad]"
    )
    watchdog_hz: float = Field(
        default=10.0, gt=0.0, description="the robot-side watchdog stops the script below this input rate [Hz]"
    )
    ready_timeout_s: float = Field(
        default=2.0,
        gt=0.0,
        le=30.0,
        description="connect and recovery wait this long for the state to show the script playing and no stop [s]",
    )
    state_timeout_s: float = Field(
        default=0.05,
        gt=0.0,
        le=1.0,
        description="no new state from the controller for this long is a lost connection (a BackendError) [s]",
    )
    camera: Literal["none", "ursim"] = Field(
        default="none",
        description="where a learned policy's wrist and environment frames come from: none, or ursim (the "
        "emulator's frame port on host)",
    )
    camera_port: int = Field(default=30040, ge=1, le=65535, description="camera: ursim: the emulator's frame port")
    max_frame_age_s: float = Field(
        default=0.3, gt=0.0, le=2.0, description="an older camera frame is an observation error (the layer stops) [s]"
    )


class RunConfig(_Strict):
    """A whole ``imrl-run`` (configs/run/default.yaml); CLI flags override its fields."""

    backend: Literal["sim", "ur"] = Field(default="sim", description="sim (MuJoCo) or ur (a UR over RTDE)")
    policy: str = Field(default="bundled", description="'bundled', 'expert', or a policy folder imrl-train wrote")
    bowl: str = "white_circular"
    food: str = "cereal"
    fill_fraction: float = Field(default=0.5, gt=0.0, le=0.9)
    scoops: int = Field(default=3, ge=1, le=1000)
    seed: int = 0
    realtime: bool = False
    robot: str = "ur3e"
    safety: str = Field(
        default="default", description="a name in configs/safety/, a YAML path, or 'off' (validation and tracking only)"
    )
    scoop_timeout_s: float = Field(default=12.0, gt=0)
    sim: SimConfig = SimConfig()
    executor: ExecutorConfig = ExecutorConfig()
    metrics: MetricsConfig = MetricsConfig()


class RecordConfig(_Strict):
    """A demonstration set for ``imrl-record`` (configs/record/*.yaml).

    Bowl i (0-based) of ``foods[j]`` is a fresh bowl; its seed (scene and policy) is
    ``seed * 1_000_000 + 1_000 * j + i`` and its fill fraction is drawn uniformly from
    ``fill_range`` by ``numpy.random.default_rng(that seed)``. ``scoops_per_bowl`` sequential
    scoops are taken from it (no refill, the arm back home between them), each recorded as its own
    demo with its ``scoop_index``: the later ones scoop from a partly emptied bowl. Bowls are
    interleaved by food (bowl N is i = N // len(foods), j = N % len(foods)), so a recording cut
    short is still balanced.
    Physics, executor and metric settings come from the run config ``run``.
    """

    bowl: str = "white_circular"
    foods: list[str] = Field(default=["cereal", "jello", "water"], min_length=1)
    demos_per_food: int = Field(default=10, ge=1, le=999, description="fresh bowls per food")
    scoops_per_bowl: int = Field(
        default=1, ge=1, le=20, description="sequential scoops from each bowl, each recorded as its own demo"
    )
    seed: int = Field(default=0, ge=0, le=1_000_000)
    fill_range: tuple[float, float] = (0.35, 0.7)
    render_size_px: int = Field(default=128, ge=32, le=1024)
    policy: str = "expert"
    robot: str = "ur3e"
    safety: str = Field(default="default", description="a name in configs/safety/, a YAML path, or 'off'")
    run: str = Field(default="default", description="the run config (configs/run/) for sim, executor and metrics")
    out: Path = Path("data/demos.hdf5")

    @field_validator("foods")
    @classmethod
    def _unique_foods(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError(f"every food may appear once, got {v}")
        if len(v) > 999:
            raise ValueError("at most 999 foods")
        return v

    @field_validator("fill_range")
    @classmethod
    def _fill_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not 0.0 < v[0] <= v[1] <= 0.9:
            raise ValueError(f"fill_range must be [low, high] with 0 < low <= high <= 0.9, got {list(v)}")
        return v

    def demo_seed(self, food_index: int, demo_index: int) -> int:
        """The seed of demo ``demo_index`` of ``foods[food_index]`` (see the class docstring)."""
        return self.seed * 1_000_000 + 1_000 * food_index + demo_index

    def demo_fill(self, seed: int) -> float:
        """The fill fraction of the demo with ``seed``: uniform in ``fill_range``."""
        import numpy as np

        return float(np.random.default_rng(seed).uniform(*self.fill_range))


class RobotConfig(_Strict):
    """A robot (configs/robot/*.yaml): its hardware joint range and speed, and the IK seed of its home."""

    name: str
    joint_names: tuple[str, str, str, str, str, str]
    position_min_rad: Vec6
    position_max_rad: Vec6
    velocity_max_rad_s: Vec6
    home_seed_q_rad: Vec6 = Field(description="the home pose is the IK solution closest to this [rad]")
    home_height_above_rim_m: float = Field(default=0.10, gt=0.0)


class ViewRangeConfig(_Strict):
    """Camera-pose variation of the food images: a free camera looking at the bowl (degrees, metres)."""

    distance_m: tuple[float, float] = (0.28, 0.45)
    elevation_deg: tuple[float, float] = (-80.0, -35.0)
    azimuth_deg: tuple[float, float] = (0.0, 360.0)
    lookat_jitter_m: float = Field(default=0.015, ge=0.0, le=0.05)
    fovy_deg: tuple[float, float] = (35.0, 50.0)


class LightingRangeConfig(_Strict):
    """Lighting variation: headlight ambient and diffuse, top-light diffuse (grey levels in [0, 1])."""

    ambient: tuple[float, float] = (0.25, 0.6)
    diffuse: tuple[float, float] = (0.3, 0.7)
    top_light: tuple[float, float] = (0.2, 0.8)


class FoodImagesConfig(_Strict):
    """The labelled food-image set (configs/food_images/*.yaml), rendered by ``imrl-food-images``.

    Every food x bowl x fill fraction is one scene (its own seed); each scene is seen from
    ``views_per_scene`` camera poses under varied lighting. ``holdout_fraction`` of the scenes of
    every food (whole scenes, so no view of a held-out scene is trained on) form the test split.
    """

    foods: list[str] = Field(default_factory=list, description="names in configs/foods/; empty = every shipped food")
    bowls: list[str] = Field(default_factory=list, description="names in configs/bowls/; empty = every shipped bowl")
    fill_fractions: list[float] = Field(default=[0.2, 0.4, 0.6, 0.8], min_length=1)
    views_per_scene: int = Field(default=6, ge=1, le=100)
    size_px: int = Field(default=128, ge=32, le=512)
    seed: int = 0
    holdout_fraction: float = Field(default=0.2, ge=0.0, lt=1.0)
    settle_s: float = Field(default=0.4, ge=0.0)
    view: ViewRangeConfig = ViewRangeConfig()
    lighting: LightingRangeConfig = LightingRangeConfig()
    sim: SimConfig = SimConfig()

    @field_validator("fill_fractions")
    @classmethod
    def _fills_in_range(cls, v: list[float]) -> list[float]:
        bad = [f for f in v if not 0.0 < f <= 0.9]
        if bad:
            raise ValueError(f"every fill fraction must lie in (0, 0.9], got {bad}")
        return v


def load_food_images(name_or_path: str = "default") -> FoodImagesConfig:
    return load(FoodImagesConfig, "food_images", name_or_path)


M = TypeVar("M", bound=BaseModel)


def _model_of(annotation: Any) -> type[BaseModel] | None:
    """The pydantic model inside an annotation (``Model``, ``Model | None``), or None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _model_of(arg)
        if found is not None:
            return found
    return None


def _format_validation_error(err: ValidationError, model: type[BaseModel], source: str) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        if e["type"] == "extra_forbidden":
            parent: type[BaseModel] | None = model
            for part in e["loc"][:-1]:
                field = parent.model_fields.get(str(part)) if parent is not None else None
                parent = _model_of(getattr(field, "annotation", None))
            valid = sorted(parent.model_fields) if parent is not None else []
            lines.append(f"unknown key {loc!r}; valid keys: {', '.join(valid)}")
        else:
            lines.append(f"{loc}: {e['msg']}")
    return f"{source}: " + "; ".join(lines)


def parse_model(model: type[M], data: Any, source: str) -> M:
    """Validate ``data`` against ``model``; raise ConfigError with a message naming each bad key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping of keys to values, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_validation_error(err, model, source)) from None


def load_yaml(path: Path) -> Any:
    return read_yaml(path)[1]


def read_yaml(path: Path) -> tuple[str, Any]:
    """A YAML file's text and its parsed data; ConfigError says what is wrong (with the line)."""
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"cannot read {path}: {err.strerror}") from None
    try:
        return text, yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}{where}: not valid YAML ({getattr(err, 'problem', err)})") from None


def available(kind: str) -> list[str]:
    """Names of the shipped configs of a kind (``bowls``, ``foods``, ``robot``, ``run``)."""
    return sorted(p.stem for p in (CONFIG_ROOT / kind).glob("*.yaml"))


def _singular(kind: str) -> str:
    return kind[:-1] if kind.endswith("s") else kind


#: a config spec with one of these suffixes is a path, never a shipped name
YAML_SUFFIXES = (".yaml", ".yml")


def resolve_path(kind: str, name_or_path: str) -> Path:
    """A shipped config name (``white_circular``) or a path to a YAML file."""
    p = Path(name_or_path)
    if p.suffix in YAML_SUFFIXES or p.exists():
        if not p.is_file():
            raise ConfigError(f"{_singular(kind)} file {name_or_path!r} does not exist")
        return p
    shipped = CONFIG_ROOT / kind / f"{name_or_path}.yaml"
    if not shipped.is_file():
        raise ConfigError(
            f"unknown {_singular(kind)} {name_or_path!r}; "
            f"valid names: {', '.join(available(kind))} (or a path to a .yaml file)"
        )
    return shipped


def spec_label(name_or_path: str) -> str:
    """How reports name a bowl or food spec: a shipped name as written, a YAML path by its file's
    stem (``configs/probe/bowls/black_circular.yaml`` -> ``black_circular``)."""
    p = Path(name_or_path)
    return p.stem if p.suffix in YAML_SUFFIXES else name_or_path


def load(model: type[M], kind: str, name_or_path: str) -> M:
    path = resolve_path(kind, name_or_path)
    return parse_model(model, load_yaml(path), str(path))


def load_bowl(name_or_path: str) -> BowlConfig:
    return load(BowlConfig, "bowls", name_or_path)


def load_food(name_or_path: str) -> FoodConfig:
    return load(FoodConfig, "foods", name_or_path)


def load_robot(name_or_path: str = "ur3e") -> RobotConfig:
    return load(RobotConfig, "robot", name_or_path)


def load_rtde(name_or_path: str = "default") -> RtdeConfig:
    return load(RtdeConfig, "rtde", name_or_path)


def load_safety(name_or_path: str = "default") -> SafetyConfig:
    return load(SafetyConfig, "safety", name_or_path)


#: the safety choice that keeps only validation, tracking and the last-line check (the baseline)
SAFETY_OFF = "off"


def load_safety_choice(name_or_path: str) -> SafetyConfig | None:
    """The safety layer a run asks for: its config, or None for ``off``. The one place that tells
    the two apart; a bad name or file is a ConfigError."""
    return None if name_or_path == SAFETY_OFF else load_safety(name_or_path)


def safety_json(name_or_path: str) -> dict[str, Any] | str:
    """What a summary records of the safety choice: the resolved config, or "off"."""
    cfg = load_safety_choice(name_or_path)
    return SAFETY_OFF if cfg is None else cfg.model_dump(mode="json")


def load_run(name_or_path: str = "default", overrides: dict[str, Any] | None = None) -> RunConfig:
    path = resolve_path("run", name_or_path)
    data = load_yaml(path) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys to values")
    data = {**data, **(overrides or {})}
    return parse_model(RunConfig, data, str(path))


def load_record(name_or_path: str = "default") -> RecordConfig:
    return load(RecordConfig, "record", name_or_path)
