"""A bench config's ``world``: overrides of its world generator's config, reaching every
generated trial, refused by name when they cannot be used."""

from __future__ import annotations

import pytest

from dfm2.eval.corridor.config import CorridorBenchConfig
from dfm2.eval.corridor.config import trial_scenario as corridor_trial
from dfm2.eval.warehouse.bench import BenchConfig, run_config
from dfm2.eval.warehouse.bench import trial_scenario as warehouse_trial
from dfm2.sim.drone.warehouse import WarehouseConfig, generate
from dfm2.sim.ground.corridor_gen import CorridorGenConfig, generate_corridor


def test_warehouse_overrides_shape_every_generated_trial() -> None:
    config = BenchConfig(trials=2, split="tune", world={"hazards_per_aisle": [1, 1]})
    scenario, seed = warehouse_trial(config, 1)
    expected = generate(seed, WarehouseConfig(hazards_per_aisle=(1, 1)))
    assert seed == 2 and scenario.hazards == expected.hazards
    assert scenario.hazards != generate(seed).hazards
    assert run_config(config).settings["world"] == {"hazards_per_aisle": [1, 1]}


def test_corridor_overrides_shape_every_generated_trial() -> None:
    world = {"n_legs": [2, 2], "leg_length_m": [3.0, 3.0]}
    config = CorridorBenchConfig(trials=1, split="tune", world=world)
    scenario, seed = corridor_trial(config, 0)
    assert len(scenario.corridor.waypoints) == 3  # two legs
    expected = generate_corridor(seed, CorridorGenConfig(n_legs=(2, 2), leg_length_m=(3.0, 3.0)))
    assert scenario.corridor == expected.corridor and scenario.surfaces == expected.surfaces


@pytest.mark.parametrize(
    ("world", "extra", "message"),
    [
        ({"aisles": 3}, {}, r"^world\.aisles: unknown key; WarehouseConfig has"),
        ({"camera": {}}, {}, r"^world\.camera: set by the bench itself"),
        ({"aisle_width_m": -1.0}, {}, r"^world\.aisle_width_m: must be > 0"),
        ({"n_aisles": 3}, {"scenario_file": "x.toml"}, r"^world: shapes generated worlds only"),
        ([1, 2], {}, r"^world: expected a mapping"),
    ],
)
def test_unusable_overrides_are_refused_by_name(world, extra: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        BenchConfig(trials=1, split="tune", world=world, **extra)
