"""Reading and writing scenario files: exact round trips, the TOML emitter, file errors."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest
from drone_scenes import DEFAULT_FAN, WEAK_VENT, aisle, box_ahead

from dfm2.sim.core.schema import ScenarioError, toml_dumps
from dfm2.sim.drone.scenario import HazardSpec, Scenario
from dfm2.sim.drone.scenario_io import (
    dump_scenario,
    load_scenario,
    loads_scenario,
    save_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from dfm2.sim.drone.warehouse import generate

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"
EXAMPLES = ("single_fan_aisle.toml", "warehouse_seed1.toml")


def _assert_tuples(obj: object) -> None:
    """No lists anywhere inside a loaded scenario (frozen, hashable, == to a built one)."""
    assert not isinstance(obj, list)
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            _assert_tuples(getattr(obj, f.name))
    elif isinstance(obj, tuple):
        for item in obj:
            _assert_tuples(item)


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_files_round_trip_exactly(name: str, tmp_path: Path) -> None:
    scenario = load_scenario(SCENARIOS / name)
    _assert_tuples(scenario)
    assert loads_scenario(dump_scenario(scenario)) == scenario
    saved = save_scenario(scenario, tmp_path / name)
    assert load_scenario(saved) == scenario
    assert saved.read_text() == dump_scenario(scenario)  # dump is a fixed point
    hash(scenario)


def test_warehouse_seed1_file_is_what_the_generator_makes() -> None:
    assert load_scenario(SCENARIOS / "warehouse_seed1.toml") == generate(1), (
        "regenerate: dfm2 scenario generate --seed 1 -o scenarios/warehouse_seed1.toml"
    )


@pytest.mark.parametrize("seed", [2, 3, 17, 123])
def test_generated_scenarios_round_trip_exactly(seed: int) -> None:
    scenario = generate(seed)
    assert loads_scenario(dump_scenario(scenario)) == scenario
    assert scenario_from_dict(scenario_to_dict(scenario)) == scenario


def test_hand_built_scenes_round_trip() -> None:
    vent = dataclasses.replace(WEAK_VENT, position_m=(12.0, 5.0, 0.2))
    body = HazardSpec(
        "window",
        "open window",
        (30.0, 8.5, 1.5),
        3.14159,
        4.0,
        1.0,
        0.3,
        2.5,
        body_size_m=(0.1, 1.2, 1.2),
    )
    for scenario in (aisle(hazards=(DEFAULT_FAN, vent, body)), box_ahead(3.0)):
        assert loads_scenario(dump_scenario(scenario)) == scenario


def test_ints_in_float_fields_are_written_and_read_as_floats() -> None:
    scenario = aisle()
    scenario = dataclasses.replace(
        scenario, time_limit_s=30, world=dataclasses.replace(scenario.world, size_m=(30, 10, 6))
    )
    text = dump_scenario(scenario)
    assert "time_limit_s = 30.0" in text and "size_m = [30.0, 10.0, 6.0]" in text
    loaded = loads_scenario(text)
    assert loaded == scenario and type(loaded.time_limit_s) is float
    assert all(type(v) is float for v in loaded.world.size_m)
    # and TOML integers where floats are expected are accepted
    assert loads_scenario(text.replace("time_limit_s = 30.0", "time_limit_s = 30")) == loaded


def test_to_dict_is_plain_and_omits_none() -> None:
    data = scenario_to_dict(aisle(hazards=(DEFAULT_FAN,)))
    assert "seed" not in data and "open_area_m" not in data["world"]
    assert "body_size_m" not in data["hazards"][0]
    assert isinstance(data["world"]["racks"], list) and isinstance(data["robot"]["start_m"], list)


@pytest.mark.parametrize(
    "text", ['quote " and backslash \\ ', "new\nline\ttab\r\x7f\x00", "ünïcødé → ☃", "", "[bold]"]
)
def test_emitter_escapes_strings(text: str) -> None:
    data = {"s": text, "nested": {"key with space": text, "a": [1, 2.5, -3e-7]}, "t": [{"x": 1}]}
    assert tomllib.loads(toml_dumps(data, header="line one\nline two")) == data


def test_emitter_writes_non_finite_floats_and_refuses_unknown_types() -> None:
    parsed = tomllib.loads(toml_dumps({"a": float("inf"), "b": -float("inf"), "c": 1e300}))
    assert parsed == {"a": float("inf"), "b": -float("inf"), "c": 1e300}
    with pytest.raises(TypeError, match="cannot write"):
        toml_dumps({"a": object()})


def test_labels_survive_a_round_trip_verbatim() -> None:
    item = dataclasses.replace(box_ahead(3.0).clutter[0], label='crate "B-7" \\ [left]\n')
    scenario = dataclasses.replace(box_ahead(3.0), clutter=(item,))
    assert loads_scenario(dump_scenario(scenario)).clutter[0].label == item.label


def test_malformed_toml_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\n[world\nsize_m = [1, 2, 3]\n')
    with pytest.raises(ScenarioError, match=r"broken\.toml: invalid TOML: .*line 2"):
        load_scenario(path)


def test_errors_inside_a_file_name_the_file_and_the_key(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    text = (SCENARIOS / "single_fan_aisle.toml").read_text()
    path.write_text(text.replace("strength_mps = 6.0", "strength_mps = -1"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: hazards[0].strength_mps: must be in (0, 30], got -1"


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"missing\.toml: cannot read"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"name = \xff\xfe\n")
    with pytest.raises(ScenarioError, match=r"binary\.toml: is not UTF-8 text"):
        load_scenario(binary)
    with pytest.raises(ScenarioError, match="text: expected a str, got bytes"):
        loads_scenario(b"name = 'x'")  # type: ignore[arg-type]


def test_save_refuses_invalid_scenarios_and_bad_paths(tmp_path: Path) -> None:
    bad = dataclasses.replace(aisle(), time_limit_s=-1.0)
    with pytest.raises(ScenarioError, match="time_limit_s: must be > 0"):
        save_scenario(bad, tmp_path / "bad.toml")
    assert not (tmp_path / "bad.toml").exists()
    with pytest.raises(ScenarioError, match=r"no-such-dir/x\.toml: cannot write"):
        save_scenario(aisle(), tmp_path / "no-such-dir" / "x.toml")
    assert list(tmp_path.iterdir()) == []


def test_save_replaces_an_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    save_scenario(aisle(), path)
    save_scenario(box_ahead(2.0), path)
    assert load_scenario(path) == box_ahead(2.0)
    assert [p.name for p in tmp_path.iterdir()] == ["s.toml"]


def test_scenario_type_is_unchanged() -> None:
    assert isinstance(load_scenario(SCENARIOS / "single_fan_aisle.toml"), Scenario)


def test_stall_limit_round_trips_and_a_bad_one_is_named() -> None:
    scenario = dataclasses.replace(aisle(), stall_limit_s=30.0)
    assert loads_scenario(dump_scenario(scenario)) == scenario
    assert "stall_limit_s" not in dump_scenario(aisle())  # None: absent
    text = dump_scenario(scenario).replace("stall_limit_s = 30.0", "stall_limit_s = 0")
    with pytest.raises(ScenarioError, match="stall_limit_s: must be > 0"):
        loads_scenario(text)


def test_a_scenario_error_crosses_a_process_pool_intact(tmp_path, capsys) -> None:
    import pickle

    from dfm2.cli import main
    from dfm2.sim.core.schema import ScenarioError

    err = ScenarioError("robot.radius_m", "must be > 0", "w.toml")
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is ScenarioError and str(back) == str(err)
    assert (back.key_path, back.problem, back.source) == ("robot.radius_m", "must be > 0", "w.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[robot]\nradius_m = -1\n')
    args = ["bench", "--scenario", str(bad), "--trials", "2", "--methods", "droan-gl"]
    assert main([*args, "--workers", "2", "--out", str(tmp_path / "run")]) == 2
    err_text = " ".join(capsys.readouterr().err.split())  # rich wraps long lines
    assert "bad.toml: world: missing required key" in err_text and "Traceback" not in err_text
