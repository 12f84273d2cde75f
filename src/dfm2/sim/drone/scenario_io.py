"""Read, write and validate warehouse scenario files (TOML); the schema is in
``docs/scenarios.md``, the machinery (types from the dataclasses' hints, errors naming
the key path, the TOML emitter) in :mod:`dfm2.sim.core.schema`. dump → load gives an
equal :class:`Scenario`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.schema import (
    GT0,
    LABEL,
    POSITIVE,
    WORLD,
    OneOf,
    ScenarioError,
    ScenarioFormat,
    check_table,
    fmt_num,
    fmt_vec,
    register_rules,
)
from dfm2.sim.drone import scenario as spec
from dfm2.sim.drone.bodies import hazard_body
from dfm2.sim.drone.scenario import HAZARD_KINDS, Scenario

_HEADER = "dfm2 scenario: schema, units and ranges in docs/scenarios.md"
_Points = list[tuple[str, Any]]

register_rules(
    {
        (Scenario, "name"): LABEL,
        (Scenario, "time_limit_s"): GT0,
        (Scenario, "seed"): (0, None, False, False),
        (Scenario, "stall_limit_s"): GT0,
        (spec.WorldSpec, "size_m"): POSITIVE,
        (spec.RackSpec, "center_m"): WORLD,
        (spec.RackSpec, "size_m"): POSITIVE,
        (spec.RackSpec, "label"): LABEL,
        (spec.AisleSpec, "name"): LABEL,
        (spec.AisleSpec, "start_m"): WORLD,
        (spec.AisleSpec, "end_m"): WORLD,
        (spec.AisleSpec, "width_m"): GT0,
        (spec.RobotSpec, "start_m"): WORLD,
        (spec.RobotSpec, "goal_m"): WORLD,
        (spec.RobotSpec, "max_speed_mps"): (0.0, 10.0, True, False),
        (spec.RobotSpec, "radius_m"): (0.0, 2.0, True, False),
        (spec.RobotSpec, "goal_tolerance_m"): GT0,
        (spec.HazardSpec, "kind"): OneOf(HAZARD_KINDS),
        (spec.HazardSpec, "label"): LABEL,
        (spec.HazardSpec, "position_m"): WORLD,
        (spec.HazardSpec, "strength_mps"): (0.0, 30.0, True, False),
        (spec.HazardSpec, "size_m"): GT0,
        (spec.HazardSpec, "gust_fraction"): (0.0, 1.0, False, True),
        (spec.HazardSpec, "gust_period_s"): GT0,
        (spec.HazardSpec, "body_size_m"): POSITIVE,
        (spec.ClutterSpec, "label"): LABEL,
        (spec.ClutterSpec, "center_m"): WORLD,
        (spec.ClutterSpec, "size_m"): POSITIVE,
    }
)


def _check_world(s: Scenario, points: _Points) -> None:
    size = s.world.size_m
    for path, p in points:
        if not all(0.0 <= x <= lim for x, lim in zip(p, size, strict=False)):
            box = " × ".join(f"[0, {fmt_num(lim)}]" for lim in size[: len(p)])
            raise ScenarioError(path, f"must lie inside the world {box} m, got {fmt_vec(p)}")
    names: set[str] = set()
    for i, a in enumerate(s.world.aisles):
        if a.name in names:
            raise ScenarioError(f"world.aisles[{i}].name", f"duplicate aisle name {a.name!r}")
        names.add(a.name)
        if a.start_m == a.end_m:
            raise ScenarioError(f"world.aisles[{i}].end_m", "must differ from start_m")
    if s.world.open_area_m is not None:
        x0, y0, x1, y1 = s.world.open_area_m
        if not (0 <= x0 < x1 <= size[0] and 0 <= y0 < y1 <= size[1]):
            raise ScenarioError(
                "world.open_area_m",
                f"must be (x0, y0, x1, y1) with 0 <= x0 < x1 <= {fmt_num(size[0])} and "
                f"0 <= y0 < y1 <= {fmt_num(size[1])}, got {fmt_vec(s.world.open_area_m)}",
            )


def _check_geometry(s: Scenario) -> None:
    racks, hazards = s.world.racks, s.hazards
    rack_boxes = BoxSet.from_boxes([(r.center_m, r.size_m, r.yaw_rad) for r in racks])
    inside = np.argwhere(rack_boxes.signed_distance([h.position_m for h in hazards]) < 0)
    if len(inside):
        i, j = (int(k) for k in inside[0])
        raise ScenarioError(
            f"hazards[{i}].position_m",
            f"{fmt_vec(hazards[i].position_m)} lies inside world.racks[{j}] ({racks[j].label!r}); "
            "a disturbance source must stand in free space",
        )
    named = [
        (f"world.racks[{i}] ({r.label!r})", (r.center_m, r.size_m, r.yaw_rad))
        for i, r in enumerate(racks)
    ]
    named += [
        (f"clutter[{i}] ({c.label!r})", (c.center_m, c.size_m, c.yaw_rad))
        for i, c in enumerate(s.clutter)
    ]
    named += [
        (
            f"the body of hazards[{i}] ({h.label!r})",
            (*hazard_body(h), h.yaw_rad if h.kind != "vent" else 0.0),
        )
        for i, h in enumerate(hazards)
    ]
    obstacles = BoxSet.from_boxes([box for _, box in named])
    r, (sx, sy, sz) = s.robot.radius_m, s.world.size_m
    for key in ("start_m", "goal_m"):
        x, y, z = p = getattr(s.robot, key)
        limits = [(z < r, "the floor"), (z > sz - r, f"the ceiling z = {fmt_num(sz)}")]
        if s.world.walls:
            limits += [(x < r, "the wall x = 0"), (x > sx - r, f"the wall x = {fmt_num(sx)}")]
            limits += [(y < r, "the wall y = 0"), (y > sy - r, f"the wall y = {fmt_num(sy)}")]
        hit = next((what for bad, what in limits if bad), None)
        if hit is None and named:
            dist, idx = obstacles.nearest([p])
            hit = named[int(idx[0])][0] if dist[0] < r else None
        if hit is not None:
            problem = f"robot sphere (radius_m {fmt_num(r)}) at {fmt_vec(p)} intersects {hit}"
            raise ScenarioError(f"robot.{key}", problem)


def validate_scenario(scenario: Scenario) -> None:
    """Raise :class:`ScenarioError` naming the key path of the first problem found.

    Checks types (tuples, finite numbers), ranges (docs/scenarios.md), points inside the
    world, hazards inside racks, and the robot's start and goal spheres against racks,
    clutter, hazard bodies, floor, ceiling and (with ``world.walls``) the walls.
    """
    points = check_table(scenario, Scenario)
    _check_world(scenario, points)
    _check_geometry(scenario)


# --------------------------------------------------------------------- dicts and TOML
WAREHOUSE_FORMAT = ScenarioFormat(Scenario, validate_scenario, _HEADER)
scenario_from_dict = WAREHOUSE_FORMAT.from_dict
scenario_to_dict = WAREHOUSE_FORMAT.to_dict
dump_scenario = WAREHOUSE_FORMAT.dumps
loads_scenario = WAREHOUSE_FORMAT.loads
load_scenario = WAREHOUSE_FORMAT.load
save_scenario = WAREHOUSE_FORMAT.save
