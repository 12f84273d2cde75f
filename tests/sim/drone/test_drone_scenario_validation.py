"""Every validation rule of dfm2.sim.drone.scenario_io names the offending key path."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from dfm2.sim.core.schema import ScenarioError, toml_dumps
from dfm2.sim.drone.scenario_io import (
    load_scenario,
    loads_scenario,
    scenario_to_dict,
    validate_scenario,
)

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"
BASE = scenario_to_dict(load_scenario(SCENARIOS / "single_fan_aisle.toml"))


def _error(mutate) -> ScenarioError:
    """Mutate a copy of the single-fan scenario, write it as TOML and load it back."""
    data = copy.deepcopy(BASE)
    mutate(data)
    with pytest.raises(ScenarioError) as info:
        loads_scenario(toml_dumps(data), source="case.toml")
    return info.value


def _parent(data: dict, path: str) -> tuple[dict | list, str | int]:
    """The container holding ``a.b[0].c`` and the last key (an int for list items)."""
    parts = path.replace("]", "").replace("[", ".").split(".")
    keys = [int(k) if k.isdigit() else k for k in parts]
    node = data
    for key in keys[:-1]:
        node = node[key]
    return node, keys[-1]


def _set(path: str, value):
    def mutate(data: dict) -> None:
        node, key = _parent(data, path)
        node[key] = value

    return mutate


def _delete(path: str):
    def mutate(data: dict) -> None:
        node, key = _parent(data, path)
        del node[key]

    return mutate


def test_base_scenario_is_valid() -> None:
    validate_scenario(loads_scenario(toml_dumps(BASE)))


def test_message_format_example() -> None:
    exc = _error(_set("hazards[0].strength_mps", -1))
    assert str(exc) == "case.toml: hazards[0].strength_mps: must be in (0, 30], got -1"
    assert exc.key_path == "hazards[0].strength_mps" and exc.source == "case.toml"


@pytest.mark.parametrize(
    ("path", "allowed"),
    [
        ("colour", "name, world, robot, camera, hazards, clutter, time_limit_s, seed"),
        ("robot.speed_mps", "start_m, goal_m, start_yaw_rad, max_speed_mps, radius_m"),
        ("camera.exposure", "width_px, height_px, fov_deg"),
        ("world.roof", "size_m, racks, aisles, open_area_m, walls"),
        ("hazards[0].strenght_mps", "kind, label, position_m, yaw_rad, strength_mps"),
        ("world.racks[1].colour", "center_m, size_m, yaw_rad, label"),
        ("world.aisles[0].length_m", "name, start_m, end_m, width_m"),
        ("clutter[3].mass_kg", "label, center_m, size_m, yaw_rad, decoy"),
    ],
)
def test_unknown_keys_are_named_with_the_allowed_ones(path: str, allowed: str) -> None:
    exc = _error(_set(path, 1))
    assert exc.key_path == path
    assert "unknown key" in str(exc) and allowed in str(exc)


@pytest.mark.parametrize(
    "path",
    [
        "world",
        "robot",
        "name",
        "robot.goal_m",
        "hazards[0].kind",
        "clutter[1].size_m",
        "world.racks[0].center_m",
        "world.aisles[0].width_m",
    ],
)
def test_missing_required_keys(path: str) -> None:
    exc = _error(_delete(path))
    assert exc.key_path == path and "missing required key" in str(exc)


def test_optional_keys_take_their_defaults() -> None:
    data = copy.deepcopy(BASE)
    for key in ("camera", "hazards", "clutter", "time_limit_s"):
        del data[key]
    del data["robot"]["radius_m"]
    scenario = loads_scenario(toml_dumps(data))
    assert scenario.hazards == () and scenario.camera.width_px == 240
    assert scenario.robot.radius_m == 0.25 and scenario.seed is None


@pytest.mark.parametrize(
    ("path", "value", "expected"),
    [
        ("camera.width_px", "wide", "expected an integer, got str 'wide'"),
        ("camera.width_px", 240.0, "expected an integer"),
        ("camera.fov_deg", True, "expected a number, got bool"),
        ("name", 5, "expected a string"),
        ("world.walls", 1, "expected a boolean"),
        ("robot.start_m", [1.0, 2.0], "expected an array of 3 numbers, got list of 2"),
        ("robot.goal_m", [1.0, "a", 2.0], "expected an array of 3 numbers"),
        ("world.open_area_m", [0.0, 0.0, 1.0], "expected an array of 4 numbers"),
        ("hazards", {"kind": "fan"}, "expected an array of tables (use double-bracket headers)"),
        ("world", 3, "expected a table, got int 3"),
        ("hazards[0]", "fan", "expected a table, got str"),
        ("seed", 1.5, "expected an integer"),
    ],
)
def test_wrong_types(path: str, value, expected: str) -> None:
    exc = _error(_set(path, value))
    assert exc.key_path == path and expected in str(exc)


@pytest.mark.parametrize(
    ("path", "value", "rule"),
    [
        ("time_limit_s", 0.0, "must be > 0, got 0"),
        ("seed", -1, "must be >= 0, got -1"),
        ("name", "  ", "must not be empty"),
        ("world.size_m", [30.0, 0.0, 6.0], "every component must be > 0, got (30, 0, 6)"),
        ("world.racks[0].size_m", [24.0, -1.0, 4.0], "every component must be > 0"),
        ("world.racks[0].label", "", "must not be empty"),
        ("world.aisles[0].width_m", 0.0, "must be > 0"),
        ("camera.width_px", 15, "must be in [16, 4096], got 15"),
        ("camera.width_px", 4097, "must be in [16, 4096], got 4097"),
        ("camera.height_px", 8, "must be in [16, 4096], got 8"),
        ("camera.fov_deg", 10.0, "must be in (10, 170), got 10"),
        ("camera.fov_deg", 170.0, "must be in (10, 170), got 170"),
        ("camera.rate_hz", 0.0, "must be in (0, 60], got 0"),
        ("camera.rate_hz", 61.0, "must be in (0, 60], got 61"),
        ("camera.max_range_m", 0.0, "must be > 0"),
        ("camera.pitch_down_deg", 91.0, "must be in [-90, 90], got 91"),
        ("robot.max_speed_mps", 0.0, "must be in (0, 10], got 0"),
        ("robot.max_speed_mps", 10.5, "must be in (0, 10], got 10.5"),
        ("robot.radius_m", 0.0, "must be in (0, 2], got 0"),
        ("robot.radius_m", 2.5, "must be in (0, 2], got 2.5"),
        ("robot.goal_tolerance_m", 0.0, "must be > 0"),
        ("hazards[0].strength_mps", 31.0, "must be in (0, 30], got 31"),
        ("hazards[0].size_m", 0.0, "must be > 0"),
        ("hazards[0].gust_fraction", 1.0, "must be in [0, 1), got 1"),
        ("hazards[0].gust_fraction", -0.1, "must be in [0, 1), got -0.1"),
        ("hazards[0].gust_period_s", 0.0, "must be > 0"),
        ("hazards[0].body_size_m", [0.3, 0.0, 0.8], "every component must be > 0"),
        ("hazards[0].kind", "heater", "must be one of fan, vent, window, got 'heater'"),
        ("hazards[0].label", "", "must not be empty"),
        ("clutter[2].size_m", [0.2, 0.2, -0.6], "every component must be > 0"),
        ("clutter[0].label", " ", "must not be empty"),
        ("hazards[0].strength_mps", float("nan"), "must be finite, got nan"),
        ("robot.start_m", [1.5, float("inf"), 1.5], "must be finite"),
    ],
)
def test_out_of_range_values(path: str, value, rule: str) -> None:
    exc = _error(_set(path, value))
    assert exc.key_path == path and rule in str(exc)


@pytest.mark.parametrize(
    ("path", "value"),
    [
        ("hazards[0].position_m", [31.0, 2.65, 1.2]),
        ("clutter[0].center_m", [8.0, -0.1, 0.25]),
        ("world.racks[0].center_m", [15.0, 1.5, 7.0]),
        ("robot.start_m", [1.5, 3.5, 6.5]),
        ("robot.goal_m", [30.5, 3.5, 1.5]),
        ("world.aisles[0].end_m", [27.0, 8.0]),
    ],
)
def test_positions_outside_the_world(path: str, value) -> None:
    exc = _error(_set(path, value))
    assert exc.key_path == path and "must lie inside the world [0, 30] × [0, 7]" in str(exc)


def test_world_level_rules() -> None:
    exc = _error(_set("world.open_area_m", [0.0, 0.0, 40.0, 7.0]))
    assert exc.key_path == "world.open_area_m" and "0 <= x0 < x1 <= 30" in str(exc)
    exc = _error(_set("world.aisles[0].end_m", [3.0, 3.5]))
    assert exc.key_path == "world.aisles[0].end_m" and "must differ from start_m" in str(exc)

    def two_aisles(data: dict) -> None:
        data["world"]["aisles"].append(dict(data["world"]["aisles"][0]))

    exc = _error(two_aisles)
    assert exc.key_path == "world.aisles[1].name" and "duplicate aisle name" in str(exc)


def test_hazard_inside_a_rack() -> None:
    exc = _error(_set("hazards[0].position_m", [15.0, 5.5, 1.2]))
    assert exc.key_path == "hazards[0].position_m"
    assert "lies inside world.racks[1] ('storage rack')" in str(exc)


@pytest.mark.parametrize(
    ("key", "point", "what"),
    [
        ("start_m", [10.0, 1.9, 1.5], "world.racks[0] ('storage rack')"),
        ("start_m", [8.0, 2.2, 0.4], "clutter[0] ('cardboard box')"),
        ("start_m", [15.0, 2.5, 1.2], "the body of hazards[0] ('industrial floor fan')"),
        ("start_m", [1.5, 3.5, 0.1], "the floor"),
        ("start_m", [1.5, 3.5, 5.9], "the ceiling z = 6"),
        ("start_m", [0.1, 3.5, 1.5], "the wall x = 0"),
        ("goal_m", [29.9, 3.5, 1.5], "the wall x = 30"),
        ("goal_m", [28.5, 6.9, 1.5], "the wall y = 7"),
        ("goal_m", [20.0, 2.3, 0.5], "clutter[3] ('blue barrel')"),
        ("goal_m", [15.0, 5.2, 3.0], "world.racks[1] ('storage rack')"),
    ],
)
def test_start_and_goal_in_collision(key: str, point: list, what: str) -> None:
    exc = _error(_set(f"robot.{key}", point))
    assert exc.key_path == f"robot.{key}"
    assert "robot sphere (radius_m 0.25)" in str(exc) and f"intersects {what}" in str(exc)


def test_walls_false_allows_a_start_near_the_bounds() -> None:
    data = copy.deepcopy(BASE)
    data["world"]["walls"] = False
    data["robot"]["start_m"] = [0.1, 3.5, 1.5]
    assert loads_scenario(toml_dumps(data)).robot.start_m == (0.1, 3.5, 1.5)


def test_validate_checks_python_built_scenarios() -> None:
    import dataclasses

    good = loads_scenario(toml_dumps(BASE))
    bad = dataclasses.replace(good, robot=dataclasses.replace(good.robot, start_m=[1.5, 3.5, 1.5]))
    with pytest.raises(ScenarioError, match=r"^robot\.start_m: expected a tuple of 3 numbers"):
        validate_scenario(bad)
    bad = dataclasses.replace(good, camera=None)
    with pytest.raises(ScenarioError, match=r"^camera: must not be None"):
        validate_scenario(bad)
    with pytest.raises(ScenarioError, match=r"^scenario: expected Scenario, got dict"):
        validate_scenario(BASE)  # type: ignore[arg-type]
