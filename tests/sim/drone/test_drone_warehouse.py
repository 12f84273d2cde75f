"""The seeded warehouse generator: layout, clutter, hazards, decoys, passability, speed."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.splits import vocabulary
from dfm2.sim.drone.bodies import hazard_body
from dfm2.sim.drone.scenario import Scenario
from dfm2.sim.drone.scenario_io import validate_scenario
from dfm2.sim.drone.warehouse import MAX_PROUD_M, PASSAGE_ALTITUDE_M, WarehouseConfig, generate
from dfm2.sim.drone.wind import HazardWindField

SEEDS = range(1, 13)
DECOY_KINDS = ("forklift", "floor-sign", "idle-fan")


def _kind_of(label: str, split: str = "tune") -> str:
    """The vocabulary kind whose ``split`` names hold ``label``."""
    v = vocabulary()
    return next(k for k in v.kinds if label in v.names(k, split))


@pytest.fixture(scope="module")
def scenarios() -> dict[int, Scenario]:
    return {seed: generate(seed) for seed in SEEDS}


def _aisle_of(s: Scenario, y: float) -> int | None:
    for i, a in enumerate(s.world.aisles):
        if abs(y - a.start_m[1]) <= a.width_m / 2:
            return i
    return None


def _obstacles(s: Scenario) -> BoxSet:
    boxes = [(r.center_m, r.size_m, r.yaw_rad) for r in s.world.racks]
    boxes += [(c.center_m, c.size_m, c.yaw_rad) for c in s.clutter]
    boxes += [(*hazard_body(h), h.yaw_rad if h.kind != "vent" else 0.0) for h in s.hazards]
    return BoxSet.from_boxes(boxes)


def _polyline(points: list[tuple[float, float, float]], step_m: float = 0.2) -> np.ndarray:
    out = []
    for a, b in zip(np.array(points[:-1]), np.array(points[1:]), strict=True):
        n = max(int(np.linalg.norm(b - a) / step_m), 1)
        out.append(a + (b - a) * np.linspace(0.0, 1.0, n + 1)[:, None])
    return np.concatenate(out)


def _max_wind(field: HazardWindField, points: np.ndarray) -> float:
    return max(float(np.linalg.norm(field(t, points), axis=1).max()) for t in np.linspace(0, 5, 6))


def test_same_seed_same_world_and_different_seeds_differ(scenarios) -> None:
    assert generate(3) == scenarios[3]
    assert len({hash(s) for s in scenarios.values()}) == len(scenarios)
    assert scenarios[1].seed == 1 and scenarios[1].name == "warehouse-seed1"


@pytest.mark.parametrize("seed", [0, -1, True, 1.5, "1", None])
def test_bad_seeds_are_refused(seed) -> None:
    with pytest.raises(ValueError, match=r"^seed: must be an integer >= 1"):
        generate(seed)


def test_generated_scenarios_are_valid(scenarios) -> None:
    # generation speed is a benchmark figure (benchmarks/bench_sim.py), not a test
    for s in scenarios.values():
        validate_scenario(s)


def test_layout_seven_aisles_between_racks_and_an_open_area(scenarios) -> None:
    s = scenarios[1]
    w = s.world
    assert len(w.aisles) == 7 and len(w.racks) == 14
    assert w.open_area_m == (0.0, 0.0, 8.0, w.size_m[1])
    racks = BoxSet.from_boxes([(r.center_m, r.size_m, r.yaw_rad) for r in w.racks])
    for a in w.aisles:
        assert a.width_m == w.aisles[0].width_m and a.start_m[0] == 8.0 and a.end_m[0] == 32.0
        y, h = a.start_m[1], a.width_m / 2
        # racks on both sides: the aisle's edges touch racks, its inside is free
        for dy, inside in ((-h - 0.05, True), (h + 0.05, True), (-h + 0.1, False), (0.0, False)):
            d = racks.nearest([(20.0, y + dy, 2.0)])[0][0]
            assert (d < 0) == inside
    assert racks.nearest([(4.0, 10.0, 1.5)])[0][0] > 3.0  # the open area is open


def test_clutter_is_dense_labelled_and_on_the_rack_faces(scenarios) -> None:
    for s in scenarios.values():
        plain = [c for c in s.clutter if not c.decoy]
        assert len(plain) > 250
        assert len({c.label for c in plain}) >= 15
        racks = BoxSet.from_boxes([(r.center_m, r.size_m, r.yaw_rad) for r in s.world.racks])
        d = racks.signed_distance([c.center_m for c in plain]).min(axis=1)
        half_depth = np.array([c.size_m[1] / 2 for c in plain])
        assert np.all(d <= half_depth + 1e-3)  # touches or overlaps a rack: sits on a shelf
        for c in plain:
            top = c.center_m[2] + c.size_m[2] / 2
            assert c.center_m[2] - c.size_m[2] / 2 >= 0.0 and top <= s.world.racks[0].size_m[2]
            i = _aisle_of(s, c.center_m[1])
            if i is not None:  # the front face sticks out at most MAX_PROUD_M
                a = s.world.aisles[i]
                front = abs(c.center_m[1] - a.start_m[1]) - c.size_m[1] / 2
                assert front >= a.width_m / 2 - MAX_PROUD_M - 1e-3


def test_hazards_per_aisle_as_configured_of_every_kind(scenarios) -> None:
    lo, hi = WarehouseConfig().hazards_per_aisle
    kinds = Counter()
    for s in scenarios.values():
        per_aisle = Counter(_aisle_of(s, h.position_m[1]) for h in s.hazards)
        assert None not in per_aisle
        assert sorted(per_aisle) == list(range(7))
        assert all(lo <= n <= hi for n in per_aisle.values())
        assert {h.kind for h in s.hazards} == {"fan", "vent", "window"}
        kinds.update(h.kind for h in s.hazards)
    assert kinds["fan"] > kinds["vent"] + kinds["window"]  # mostly fans


def test_no_hazard_inside_a_rack_and_hazards_are_placed_by_the_rules(scenarios) -> None:
    for s in scenarios.values():
        racks = BoxSet.from_boxes([(r.center_m, r.size_m, r.yaw_rad) for r in s.world.racks])
        assert racks.signed_distance([h.position_m for h in s.hazards]).min() > 0.2
        bodies = [(*hazard_body(h), h.yaw_rad) for h in s.hazards if h.kind == "fan"]
        assert racks.signed_distance(BoxSet.from_boxes(bodies).centers_m).min() > 0
        for h in s.hazards:
            a = s.world.aisles[_aisle_of(s, h.position_m[1])]
            if h.kind == "fan":
                assert 1.0 <= h.position_m[2] <= 1.8 and h.position_m[2] + h.size_m / 2 <= 2.1
                across = abs(abs(math.sin(h.yaw_rad)))  # 1 when blowing straight across
                assert across >= math.cos(math.radians(30.0)) - 1e-3
                # blowing away from the rack face it stands at
                assert np.sign(math.sin(h.yaw_rad)) == np.sign(a.start_m[1] - h.position_m[1])
                assert 11.0 <= h.position_m[0] <= 28.0
            elif h.kind == "window":
                assert h.position_m[0] == s.world.size_m[0]  # in the far wall
                assert math.cos(h.yaw_rad) < 0  # blowing into the building
            assert h.label.strip() and 0 < h.strength_mps <= WarehouseConfig().fan_strength_mps[1]


def test_decoys_are_present_and_do_not_block(scenarios) -> None:
    for s in scenarios.values():
        decoys = [c for c in s.clutter if c.decoy]
        assert tuple(_kind_of(c.label) for c in decoys) == DECOY_KINDS
        forklift = decoys[0]
        assert forklift.center_m[0] < 4.0  # open area, near the wall
        for c in decoys[1:]:
            a = s.world.aisles[_aisle_of(s, c.center_m[1])]
            assert abs(c.center_m[1] - a.start_m[1]) >= a.width_m / 2 - 0.7  # at an aisle edge


def test_mission_starts_in_the_open_area_and_ends_down_an_aisle(scenarios) -> None:
    goal_aisles = set()
    for s in scenarios.values():
        r = s.robot
        x0, _, x1, _ = s.world.open_area_m
        assert x0 < r.start_m[0] < x1 and r.start_m[2] == 1.5 and r.goal_m[2] == 1.5
        i = _aisle_of(s, r.goal_m[1])
        assert i is not None and r.goal_m[1] == s.world.aisles[i].start_m[1]
        assert r.goal_m[0] == s.world.aisles[i].end_m[0] - 1.0
        assert r.max_speed_mps == 2.5 and s.time_limit_s > 30.0
        goal_aisles.add(i)
        # the straight line start → goal is collision-free (a geometry-only planner's
        # path), with 0.1 m to spare: a 1.1 m fan yawed 18° reaches 0.39 m from it
        line = _polyline([r.start_m, r.goal_m])
        assert _obstacles(s).nearest(line)[0].min() >= r.radius_m + 0.1
    assert len(goal_aisles) >= 4


def test_every_aisle_has_a_calm_collision_free_passage(scenarios) -> None:
    """The documented passability rule, checked with the wind model and the geometry."""
    for seed, s in scenarios.items():
        obstacles = _obstacles(s)
        field = HazardWindField(s.hazards, obstacles=obstacles)  # as the simulator blows
        gx, _, gz = s.robot.goal_m
        for a in s.world.aisles:
            y, z = a.start_m[1], PASSAGE_ALTITUDE_M
            options = []
            for side in (-1.0, 1.0):
                lane = y + side * a.width_m / 4
                path = _polyline(
                    [(a.start_m[0] - 1.0, lane, z), (gx, lane, z), (gx, y, z), (gx, y, gz)]
                )
                clear = float(obstacles.nearest(path)[0].min())
                options.append((_max_wind(field, path), clear))
            wind, clear = min(options)
            # ≤ 2 m/s pushes the drone < 0.1 m (docs/simulator.md): calm enough to pass
            assert wind <= 2.0 and clear >= s.robot.radius_m, (seed, a.name, options)
            # ... while the cruise centre line at 1.5 m does meet the aisle's hazards
            line = _polyline([(a.start_m[0], y, 1.5), (a.end_m[0], y, 1.5)])
            assert _max_wind(field, line) >= 1.5, (seed, a.name)


def test_custom_config() -> None:
    cfg = WarehouseConfig(n_aisles=3, hazards_per_aisle=(1, 1), n_decoys=0, clutter_per_m=0.0)
    s = generate(5, cfg)
    assert len(s.world.aisles) == 3 and len(s.world.racks) == 6
    assert len(s.hazards) == 3 and all(h.kind == "fan" for h in s.hazards)
    assert s.clutter == ()


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_aisles": 0}, "n_aisles"),
        ({"aisle_width_m": -3.0}, "aisle_width_m"),
        ({"hazards_per_aisle": (3, 2)}, "hazards_per_aisle"),
        ({"hazards_per_aisle": (2, 9)}, "hazards_per_aisle"),
        ({"fan_strength_mps": (8.0, 4.0)}, "fan_strength_mps"),
        ({"hazard_kind_weights": (0.0, 0.0, 0.0)}, "hazard_kind_weights"),
        ({"rack_height_m": 7.0}, "rack_height_m"),
    ],
)
def test_bad_configs_are_refused(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=f"^{name}: "):
        WarehouseConfig(**kwargs)
    with pytest.raises(ValueError, match="^config: "):
        generate(1, {"n_aisles": 7})  # type: ignore[arg-type]
