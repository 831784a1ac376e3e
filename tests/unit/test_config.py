"""Config models and loader: shipped files load, typos and bad values fail with clear messages."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from imrl_ctrl.config import (
    BowlConfig,
    ConfigError,
    FoodConfig,
    RobotConfig,
    RunConfig,
    SimConfig,
    SolidPhase,
    available,
    load_bowl,
    load_food,
    load_robot,
    load_run,
    parse_model,
)

BOWL: dict[str, Any] = {
    "name": "b",
    "shape": "circular",
    "inner_diameter_m": 0.12,
    "depth_m": 0.06,
    "wall_thickness_m": 0.006,
    "color_rgba": [0.9, 0.9, 0.9, 1.0],
}
FOOD_MIN: dict[str, Any] = {
    "name": "f",
    "food_type": "f",
    "property": "granular",
    "color_rgba": [0.5, 0.5, 0.5, 1.0],
    "particle_radius_m": 0.005,
}
SOLIDS: dict[str, Any] = {"fraction": 0.2, "particle_radius_m": 0.007}


def _valid_keys_listed(msg: str, model: type) -> bool:
    _, sep, tail = msg.partition("valid keys:")
    return bool(sep) and all(k in tail for k in model.model_fields)  # type: ignore[attr-defined]


def _write(tmp_path: Path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


# --- shipped files ------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["bowls", "foods", "robot", "run"])
def test_every_kind_ships_configs(kind: str) -> None:
    assert available(kind), f"no configs in configs/{kind}"


@pytest.mark.parametrize("name", available("bowls"))
def test_shipped_bowls_load(name: str) -> None:
    b = load_bowl(name)
    assert isinstance(b, BowlConfig) and b.name == name
    assert b.volume_m3 > 0


@pytest.mark.parametrize("name", available("foods"))
def test_shipped_foods_load(name: str) -> None:
    f = load_food(name)
    assert isinstance(f, FoodConfig) and f.name == name
    assert f.friction_resolved >= 0 and f.density_resolved > 0 and f.cohesion_resolved >= 0


@pytest.mark.parametrize("name", available("robot"))
def test_shipped_robots_load(name: str) -> None:
    r = load_robot(name)
    assert isinstance(r, RobotConfig) and len(r.joint_names) == 6
    assert all(lo < hi for lo, hi in zip(r.position_min_rad, r.position_max_rad, strict=True))


@pytest.mark.parametrize("name", available("run"))
def test_shipped_runs_load_and_name_shipped_configs(name: str) -> None:
    r = load_run(name)
    assert isinstance(r, RunConfig)
    assert r.bowl in available("bowls") and r.food in available("foods") and r.robot in available("robot")


def test_shipped_paper_bowl_matches_its_comment() -> None:
    assert load_bowl("white_circular").volume_m3 == pytest.approx(0.701e-3, rel=2e-3)


# --- unknown keys -------------------------------------------------------------------------------


def test_unknown_bowl_key_is_named_with_the_valid_keys() -> None:
    with pytest.raises(ConfigError) as exc:
        parse_model(BowlConfig, {**BOWL, "inner_diametre_m": 0.1}, "bowl.yaml")
    msg = str(exc.value)
    assert "bowl.yaml" in msg and "'inner_diametre_m'" in msg
    assert _valid_keys_listed(msg, BowlConfig)


def test_unknown_food_key_is_named_with_the_valid_keys() -> None:
    with pytest.raises(ConfigError) as exc:
        parse_model(FoodConfig, {**FOOD_MIN, "frction": 0.5}, "food.yaml")
    msg = str(exc.value)
    assert "'frction'" in msg and _valid_keys_listed(msg, FoodConfig)


def test_unknown_run_key_in_a_file(tmp_path: Path) -> None:
    path = _write(tmp_path, "run.yaml", "bowl: white_circular\nscoopz: 3\n")
    with pytest.raises(ConfigError) as exc:
        load_run(path)
    msg = str(exc.value)
    assert "'scoopz'" in msg and _valid_keys_listed(msg, RunConfig)


def test_unknown_nested_run_key_lists_the_nested_models_keys(tmp_path: Path) -> None:
    path = _write(tmp_path, "run.yaml", "sim:\n  physics_dtt: 0.002\n")
    with pytest.raises(ConfigError) as exc:
        load_run(path)
    msg = str(exc.value)
    assert "'sim.physics_dtt'" in msg
    assert _valid_keys_listed(msg, SimConfig)
    assert "scoops" not in msg  # the nested model's keys, not the top level's


def test_unknown_nested_run_key_via_overrides() -> None:
    with pytest.raises(ConfigError, match=r"executor\.servo_hzz"):
        load_run("default", {"executor": {"servo_hzz": 500.0}})


def test_unknown_key_in_optional_nested_solids_lists_the_solid_keys() -> None:
    food = {**FOOD_MIN, "property": "mixture", "solids": {**SOLIDS, "colour_rgba": [1.0, 1.0, 1.0, 1.0]}}
    with pytest.raises(ConfigError) as exc:
        parse_model(FoodConfig, food, "soup.yaml")
    msg = str(exc.value)
    assert "'solids.colour_rgba'" in msg
    assert _valid_keys_listed(msg, SolidPhase)


# --- foods: defaults and variants ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("prop", "friction", "cohesion", "density"),
    [("granular", 0.8, 0.0, 600.0), ("liquid", 0.0, 0.0, 1000.0), ("semi_solid", 0.6, 1.0, 1050.0)],
)
def test_minimal_food_resolves_defaults_from_its_property(
    prop: str, friction: float, cohesion: float, density: float
) -> None:
    f = parse_model(FoodConfig, {**FOOD_MIN, "property": prop}, "food.yaml")
    assert f.friction is None and f.cohesion is None and f.density_kg_m3 is None
    assert f.friction_resolved == friction
    assert f.cohesion_resolved == cohesion
    assert f.density_resolved == density


def test_mixture_defaults_and_explicit_values_win() -> None:
    f = parse_model(FoodConfig, {**FOOD_MIN, "property": "mixture", "solids": SOLIDS}, "soup.yaml")
    assert (f.friction_resolved, f.cohesion_resolved, f.density_resolved) == (0.0, 0.0, 1000.0)
    g = parse_model(FoodConfig, {**FOOD_MIN, "friction": 0.3, "cohesion": 2.0, "density_kg_m3": 700}, "f.yaml")
    assert (g.friction_resolved, g.cohesion_resolved, g.density_resolved) == (0.3, 2.0, 700.0)


def test_mixture_without_solids_fails() -> None:
    with pytest.raises(ConfigError, match="solids"):
        parse_model(FoodConfig, {**FOOD_MIN, "property": "mixture"}, "soup.yaml")


@pytest.mark.parametrize("prop", ["granular", "liquid", "semi_solid"])
def test_solids_with_a_non_mixture_fails(prop: str) -> None:
    with pytest.raises(ConfigError, match="mixture"):
        parse_model(FoodConfig, {**FOOD_MIN, "property": prop, "solids": SOLIDS}, "food.yaml")


def test_unknown_property_fails() -> None:
    with pytest.raises(ConfigError, match="property"):
        parse_model(FoodConfig, {**FOOD_MIN, "property": "gas"}, "food.yaml")


def test_missing_required_food_field_fails() -> None:
    food = {k: v for k, v in FOOD_MIN.items() if k != "particle_radius_m"}
    with pytest.raises(ConfigError, match="particle_radius_m"):
        parse_model(FoodConfig, food, "food.yaml")


@pytest.mark.parametrize("rgba", [[1.2, 0.0, 0.0, 1.0], [0.5, -0.1, 0.5, 1.0], [0.5, 0.5, 0.5, 1.01]])
def test_rgba_outside_unit_interval_fails(rgba: list[float]) -> None:
    with pytest.raises(ConfigError, match="color_rgba"):
        parse_model(BowlConfig, {**BOWL, "color_rgba": rgba}, "bowl.yaml")
    with pytest.raises(ConfigError, match="color_rgba"):
        parse_model(FoodConfig, {**FOOD_MIN, "color_rgba": rgba}, "food.yaml")
    with pytest.raises(ConfigError, match="color_rgba"):
        parse_model(
            FoodConfig, {**FOOD_MIN, "property": "mixture", "solids": {**SOLIDS, "color_rgba": rgba}}, "food.yaml"
        )


def test_rgba_bounds_are_inclusive() -> None:
    b = parse_model(BowlConfig, {**BOWL, "color_rgba": [0.0, 1.0, 0.0, 1.0]}, "bowl.yaml")
    assert b.color_rgba == (0.0, 1.0, 0.0, 1.0)


def test_out_of_range_bowl_dimension_fails() -> None:
    with pytest.raises(ConfigError, match="depth_m"):
        parse_model(BowlConfig, {**BOWL, "depth_m": 0.5}, "bowl.yaml")


def test_non_mapping_data_fails() -> None:
    with pytest.raises(ConfigError, match="mapping"):
        parse_model(BowlConfig, [1, 2, 3], "bowl.yaml")


# --- names and paths ----------------------------------------------------------------------------


def test_unknown_bowl_name_lists_the_valid_names() -> None:
    with pytest.raises(ConfigError) as exc:
        load_bowl("white_circle")
    msg = str(exc.value)
    assert "'white_circle'" in msg
    for name in available("bowls"):
        assert name in msg
    assert "white_circular" in msg


def test_unknown_food_name_lists_the_valid_names() -> None:
    with pytest.raises(ConfigError) as exc:
        load_food("spaghetti")
    assert all(name in str(exc.value) for name in available("foods"))


def test_missing_yaml_path_fails_clearly(tmp_path: Path) -> None:
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError, match="does not exist") as exc:
        load_bowl(str(missing))
    assert "nope.yaml" in str(exc.value)


def test_a_yaml_path_loads(tmp_path: Path) -> None:
    path = _write(tmp_path, "mine.yaml", "\n".join(f"{k}: {v}" for k, v in BOWL.items()) + "\n")
    assert load_bowl(path).inner_diameter_m == 0.12


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("name: x\nshape: circular\ndepth_m: 0.05\n  bad: 1\n", 4),
        ("name: x\ncolor_rgba: [1, 2\nshape: circular\n", 3),
        ("\tname: x\n", 1),
    ],
)
def test_invalid_yaml_names_the_line(tmp_path: Path, text: str, line: int) -> None:
    path = _write(tmp_path, "bad.yaml", text)
    with pytest.raises(ConfigError) as exc:
        load_bowl(path)
    msg = str(exc.value)
    assert f"line {line}:" in msg and "not valid YAML" in msg and "bad.yaml" in msg


def test_empty_yaml_is_not_a_bowl(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="mapping"):
        load_bowl(_write(tmp_path, "empty.yaml", ""))


def test_empty_run_yaml_is_all_defaults(tmp_path: Path) -> None:
    assert load_run(_write(tmp_path, "empty.yaml", "")) == RunConfig()


# --- run overrides ------------------------------------------------------------------------------


def test_run_overrides_apply() -> None:
    base = load_run("default")
    r = load_run("default", {"scoops": 4, "food": "rice"})
    assert r.scoops == 4 and r.food == "rice"
    assert base.scoops != 4
    assert r.bowl == base.bowl and r.sim == base.sim  # untouched fields keep the file's values


@pytest.mark.parametrize(
    ("override", "key"),
    [({"scoops": 0}, "scoops"), ({"fill_fraction": 1.5}, "fill_fraction"), ({"backend": "rtde"}, "backend")],
)
def test_bad_run_override_fails(override: dict[str, Any], key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        load_run("default", override)


def test_run_config_is_frozen() -> None:
    r = load_run("default")
    with pytest.raises(ValueError):
        r.scoops = 5


def test_reports_name_a_yaml_path_by_its_file_and_a_shipped_name_as_written() -> None:
    from imrl_ctrl.config import spec_label

    assert spec_label("white_circular") == "white_circular"
    assert spec_label("configs/probe/bowls/black_circular.yaml") == "black_circular"
    assert spec_label("my_foods/honey.yml") == "honey"
