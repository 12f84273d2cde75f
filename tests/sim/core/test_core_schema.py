"""The scenario-file machinery on a schema of its own (what a new embodiment writes)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest

from dfm2.sim.core.schema import (
    GT0,
    LABEL,
    WORLD,
    OneOf,
    ScenarioError,
    ScenarioFormat,
    check_table,
    register_rules,
)
from dfm2.sim.core.world import check_seed


@dataclass(frozen=True)
class Buoy:
    label: str
    position_m: tuple[float, float, float]
    colour: str = "red"


@dataclass(frozen=True)
class Harbour:
    name: str
    depth_m: float
    buoys: tuple[Buoy, ...] = field(default_factory=tuple)
    tide_s: float | None = None


register_rules(
    {
        (Harbour, "name"): LABEL,
        (Harbour, "depth_m"): GT0,
        (Harbour, "tide_s"): GT0,
        (Buoy, "label"): LABEL,
        (Buoy, "position_m"): WORLD,
        (Buoy, "colour"): OneOf(("red", "green")),
    }
)


def _validate(h: Harbour) -> None:
    for path, p in check_table(h, Harbour):
        if p[2] > 0.0:
            raise ScenarioError(path, f"a buoy floats at z <= 0, got {p[2]}")


HARBOUR = ScenarioFormat(Harbour, _validate, "harbour file")
GOOD = Harbour("north", 4.0, (Buoy("mooring buoy", (1.0, 2.0, 0.0), "green"),))


def test_round_trip_through_toml_and_a_file(tmp_path: Path) -> None:
    text = HARBOUR.dumps(GOOD)
    assert text.startswith("# harbour file\n") and "[[buoys]]" in text
    assert "tide_s" not in text  # None fields are omitted
    assert HARBOUR.loads(text) == GOOD
    path = HARBOUR.save(GOOD, tmp_path / "h.toml")
    assert HARBOUR.load(path) == GOOD
    assert not list(tmp_path.glob(".*tmp*"))  # the temporary file was renamed away


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"name": "n"}, r"^depth_m: missing required key"),
        ({"name": "n", "depth_m": -1.0}, r"^depth_m: must be > 0, got -1"),
        ({"name": " ", "depth_m": 1.0}, r"^name: must not be empty"),
        ({"name": "n", "depth_m": 1.0, "deep": 1}, r"^deep: unknown key \(allowed: name, depth_m"),
        (
            {"name": "n", "depth_m": 1.0, "buoys": [{"label": "b", "position_m": [0, 0]}]},
            r"^buoys\[0\]\.position_m: expected an array of 3 numbers",
        ),
        (
            {"name": "n", "depth_m": 1.0, "buoys": [{"label": "b", "position_m": [0, 0, 1]}]},
            r"^buoys\[0\]\.position_m: a buoy floats at z <= 0",
        ),
        (
            {
                "name": "n",
                "depth_m": 1.0,
                "buoys": [{"label": "b", "position_m": [0, 0, 0], "colour": "blue"}],
            },
            r"^buoys\[0\]\.colour: must be one of red, green, got 'blue'",
        ),
        ({"name": "n", "depth_m": float("nan")}, r"^depth_m: must be finite"),
        ({"name": "n", "depth_m": True}, r"^depth_m: expected a number, got bool"),
    ],
)
def test_errors_name_the_key_path(data: dict, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        HARBOUR.from_dict(data)


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "n"\ndepth_m = 0\n')
    with pytest.raises(ScenarioError, match=r"bad\.toml: depth_m: must be > 0, got 0"):
        HARBOUR.load(bad)
    bad.write_text("name = ")
    with pytest.raises(ScenarioError, match=r"bad\.toml: invalid TOML"):
        HARBOUR.load(bad)
    with pytest.raises(ScenarioError, match=r"missing\.toml: cannot read"):
        HARBOUR.load(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match=r"x\.toml: cannot write"):
        HARBOUR.save(GOOD, tmp_path / "no-such-dir" / "x.toml")


@pytest.mark.parametrize("seed", [0, -3, 1.5, True, "1", None])
def test_seed_rule_refuses(seed: object) -> None:
    with pytest.raises(ValueError, match=r"^seed: must be an integer >= 1"):
        check_seed(seed)


def test_seed_rule_accepts_integral_numbers() -> None:
    import numpy as np

    assert check_seed(3) == 3 and check_seed(np.int64(7)) == 7 and check_seed(2.0) == 2
