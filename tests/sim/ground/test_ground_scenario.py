"""Corridor scenarios: the seeded generator, TOML round trips, validation naming keys."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from dfm2.sim.core.schema import ScenarioError, toml_dumps
from dfm2.sim.core.splits import vocabulary
from dfm2.sim.ground.corridor import arc_length, corridor_geometry, distance_to_centerline
from dfm2.sim.ground.corridor_gen import generate_corridor, nominal_corridor
from dfm2.sim.ground.corridor_io import (
    corridor_to_dict,
    dump_corridor,
    load_corridor,
    loads_corridor,
    save_corridor,
    validate_corridor,
)

BASE = corridor_to_dict(generate_corridor(3))


def test_generator_is_deterministic_and_varies_with_seed() -> None:
    assert generate_corridor(7) == generate_corridor(7)
    assert generate_corridor(7) != generate_corridor(8)


@pytest.mark.parametrize("seed", range(1, 9))
def test_generated_corridors_have_the_paper_structure(seed: int) -> None:
    s = generate_corridor(seed)
    assert s.corridor.width_m == 2.5
    assert 18.0 <= arc_length(s.corridor) <= 36.0
    assert len(s.corridor.waypoints) >= 4  # at least two turns
    sheets = [x for x in s.surfaces if x.label in vocabulary().names("sheet", "tune")]
    assert len(sheets) == len(s.surfaces) >= 2 and all(x.texture <= 0.05 for x in sheets)
    assert 1 <= len(s.torches) <= 2
    assert all(t.label in vocabulary().names("torch", "tune") for t in s.torches)
    # sheets sit at turns: within a corridor width of a corner
    corners = np.array([w.xy_m for w in s.corridor.waypoints[1:-1]])
    for x in sheets:
        assert np.min(np.linalg.norm(corners - np.array(x.center_m[:2]), axis=1)) < 3.5
    # the robot fits between the walls at start and goal
    pts = np.array([s.robot.start_xy_m, s.robot.goal_xy_m])
    assert np.all(distance_to_centerline(s.corridor, pts) < 0.01)
    geo = corridor_geometry(s)
    assert geo.boxes.nearest([[*s.robot.start_xy_m, 0.3]])[0][0] > 0.5


def test_nominal_copy_is_textured_and_dark() -> None:
    s = nominal_corridor(generate_corridor(2))
    assert all(x.texture == 1.0 for x in s.surfaces)
    assert all(t.intensity == 0.0 for t in s.torches)


def test_toml_round_trip_string_and_file(tmp_path) -> None:
    s = generate_corridor(4)
    assert loads_corridor(dump_corridor(s)) == s
    path = save_corridor(s, tmp_path / "c.toml")
    assert load_corridor(path) == s
    assert "[[corridor.waypoints]]" in path.read_text()


def _error(mutate) -> ScenarioError:
    data = copy.deepcopy(BASE)
    mutate(data)
    with pytest.raises(ScenarioError) as info:
        loads_corridor(toml_dumps(data), source="case.toml")
    return info.value


@pytest.mark.parametrize(
    ("key", "mutate"),
    [
        ("surfaces[0].texture", lambda d: d["surfaces"][0].update(texture=2.0)),
        ("surfaces[0].rgb", lambda d: d["surfaces"][0].update(rgb=[0.0, 2.0, 0.0])),
        ("corridor.width_m", lambda d: d["corridor"].update(width_m=0.1)),
        (
            "torches[0].beam_half_angle_deg",
            lambda d: d["torches"][0].update(beam_half_angle_deg=95),
        ),
        ("torches[0].intensity", lambda d: d["torches"][0].update(intensity=-1)),
        ("robot.width_m", lambda d: d["robot"].update(width_m=0.0)),
        ("robot.start_xy_m", lambda d: d["robot"].update(start_xy_m=[-50.0, -50.0])),
        ("robot.goal_xy_m", lambda d: d["robot"].update(goal_xy_m=[1.0])),
        ("robot.max_goal_error_m", lambda d: d["robot"].update(max_goal_error_m=0.1)),
        ("laser.n_beams", lambda d: d["laser"].update(n_beams=1)),
        ("camera.fov_deg", lambda d: d["camera"].update(fov_deg=200.0)),
        ("objects[0].center_m", lambda d: d["objects"][0].update(center_m=[500.0, 0.0, 0.5])),
        (
            "corridor.waypoints[1].xy_m",
            lambda d: d["corridor"]["waypoints"][1].update(
                xy_m=d["corridor"]["waypoints"][0]["xy_m"]
            ),
        ),
        ("corridor.colour", lambda d: d["corridor"].update(colour="red")),
        ("time_limit_s", lambda d: d.update(time_limit_s=0.0)),
        ("corridor", lambda d: d.pop("corridor")),
    ],
)
def test_validation_errors_name_the_key(key: str, mutate) -> None:
    err = _error(mutate)
    assert err.key_path == key
    assert str(err).startswith(f"case.toml: {key}")


def test_validate_refuses_wrong_type_and_bad_seed() -> None:
    with pytest.raises(ScenarioError, match="scenario"):
        validate_corridor("not a scenario")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="seed"):
        generate_corridor(0)
    bad = replace(generate_corridor(1), time_limit_s=float("nan"))
    with pytest.raises(ScenarioError, match="time_limit_s"):
        validate_corridor(bad)


def test_load_missing_file_names_it(tmp_path) -> None:
    with pytest.raises(ScenarioError, match="nope.toml"):
        load_corridor(tmp_path / "nope.toml")
