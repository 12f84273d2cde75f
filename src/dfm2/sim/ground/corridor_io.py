"""Read, write and validate corridor scenario files (TOML); schema in ``docs/corridor.md``.

The machinery is :mod:`dfm2.sim.core.schema`, as for the warehouse files: types follow
the dataclasses' hints, every problem is a
:class:`~dfm2.sim.core.schema.ScenarioError` whose message starts with the key path
(``surfaces[1].texture: must be in [0, 1], got 2``), preceded by the file name for
files, and dump → load gives an equal :class:`CorridorScenario`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dfm2.sim.core.schema import (
    GT0,
    LABEL,
    POSITIVE,
    UNIT,
    WORLD,
    ScenarioError,
    ScenarioFormat,
    check_table,
    fmt_num,
    register_rules,
)
from dfm2.sim.ground.corridor import WALL_THICKNESS_M as _WALL
from dfm2.sim.ground.corridor import (
    CorridorScenario,
    CorridorSpec,
    GroundRobotSpec,
    LaserSpec,
    SurfaceSpec,
    TorchSpec,
    centerline,
    corridor_geometry,
    distance_to_centerline,
)

_HEADER = "dfm2 corridor scenario: schema, units and ranges in docs/corridor.md"
register_rules(
    {
        (CorridorScenario, "name"): LABEL,
        (CorridorScenario, "time_limit_s"): GT0,
        (CorridorScenario, "seed"): (0, None, False, False),
        (CorridorSpec, "width_m"): (0.5, 10.0, False, False),
        (CorridorSpec, "wall_height_m"): (0.5, 10.0, False, False),
        (CorridorSpec, "wall_label"): LABEL,
        (SurfaceSpec, "label"): LABEL,
        (SurfaceSpec, "center_m"): WORLD,
        (SurfaceSpec, "size_m"): POSITIVE,
        (SurfaceSpec, "texture"): UNIT,
        (TorchSpec, "position_m"): WORLD,
        (TorchSpec, "label"): LABEL,
        (TorchSpec, "beam_half_angle_deg"): (0.0, 90.0, True, True),
        (TorchSpec, "range_m"): GT0,
        (TorchSpec, "intensity"): UNIT,
        (GroundRobotSpec, "width_m"): (0.0, 2.0, True, False),
        (GroundRobotSpec, "max_speed_mps"): (0.0, 5.0, True, False),
        (GroundRobotSpec, "max_yaw_rate_radps"): (0.0, 10.0, True, False),
        (GroundRobotSpec, "max_accel_mps2"): GT0,
        (GroundRobotSpec, "max_yaw_accel_radps2"): GT0,
        (GroundRobotSpec, "goal_tolerance_m"): GT0,
        (GroundRobotSpec, "max_goal_error_m"): GT0,
        (GroundRobotSpec, "camera_height_m"): (0.0, 3.0, True, False),
        (GroundRobotSpec, "camera_forward_m"): (0.0, 1.0, False, False),
        (GroundRobotSpec, "laser_height_m"): (0.0, 3.0, True, False),
        (LaserSpec, "n_beams"): (3, 4000, False, False),
        (LaserSpec, "fov_deg"): (0.0, 360.0, True, False),
        (LaserSpec, "max_range_m"): GT0,
    }
)


def _num(v: float) -> str:
    return fmt_num(v, digits=4)


def _check_corridor(c: CorridorSpec) -> None:
    if len(c.waypoints) < 2:
        raise ScenarioError("corridor.waypoints", f"needs at least 2, got {len(c.waypoints)}")
    C = centerline(c)
    seg = np.diff(C, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    for k, length in enumerate(lengths):
        if length < c.width_m:
            raise ScenarioError(
                f"corridor.waypoints[{k + 1}].xy_m",
                f"segment {k} is {_num(length)} m long, shorter than the width {_num(c.width_m)} m",
            )
    for k in range(1, len(C) - 1):
        u, v = seg[k - 1] / lengths[k - 1], seg[k] / lengths[k]
        turn = math.degrees(math.acos(float(np.clip(u @ v, -1.0, 1.0))))
        if turn > 120.0:
            raise ScenarioError(
                f"corridor.waypoints[{k}].xy_m", f"turns by {turn:.0f} deg (at most 120)"
            )


def _check_places(s: CorridorScenario, points: list[tuple[str, Any]]) -> None:
    reach = s.corridor.width_m / 2.0 + _WALL + 0.5
    for path, p in points:
        d = float(distance_to_centerline(s.corridor, np.asarray(p[:2])[None])[0])
        if d > reach or not 0.0 <= p[2] <= s.corridor.wall_height_m:
            raise ScenarioError(
                path,
                f"({', '.join(_num(v) for v in p)}) is not in the corridor (within "
                f"{_num(reach)} m of its centre line, 0 <= z <= {_num(s.corridor.wall_height_m)})",
            )
    for i, surf in enumerate(s.surfaces):
        if not all(0.0 <= v <= 1.0 for v in surf.rgb):
            raise ScenarioError(
                f"surfaces[{i}].rgb", f"every component must be in [0, 1], got {surf.rgb}"
            )
    r = s.robot
    if r.max_goal_error_m < r.goal_tolerance_m:
        raise ScenarioError(
            "robot.max_goal_error_m",
            f"must be >= goal_tolerance_m ({_num(r.goal_tolerance_m)}), "
            f"got {_num(r.max_goal_error_m)}",
        )
    geo = corridor_geometry(s)
    radius = r.width_m / 2.0
    for key in ("start_xy_m", "goal_xy_m"):
        xy = np.asarray(getattr(r, key), dtype=float)
        d = float(distance_to_centerline(s.corridor, xy[None])[0])
        if d > s.corridor.width_m / 2.0 - radius:
            raise ScenarioError(
                f"robot.{key}",
                f"({_num(xy[0])}, {_num(xy[1])}) is {_num(d)} m from the centre line; the robot "
                f"(radius {_num(radius)} m) must fit inside the "
                f"{_num(s.corridor.width_m)} m corridor",
            )
        if len(geo.boxes):
            dist, idx = geo.boxes.nearest([[xy[0], xy[1], r.laser_height_m]])
            if dist[0] < radius:
                raise ScenarioError(
                    f"robot.{key}",
                    f"the robot disc at ({_num(xy[0])}, {_num(xy[1])}) intersects "
                    f"{geo.labels[int(idx[0])]!r}",
                )


def validate_corridor(scenario: CorridorScenario) -> None:
    """Raise :class:`ScenarioError` naming the key path of the first problem: types and
    ranges, the centre line (≥ 2 waypoints, segments at least as long as the corridor
    is wide, turns ≤ 120°), surfaces / torches / objects in the corridor, the robot's
    start and goal inside it and clear of every box."""
    points = check_table(scenario, CorridorScenario)
    _check_corridor(scenario.corridor)
    _check_places(scenario, points)


CORRIDOR_FORMAT = ScenarioFormat(CorridorScenario, validate_corridor, _HEADER)
corridor_from_dict = CORRIDOR_FORMAT.from_dict
corridor_to_dict = CORRIDOR_FORMAT.to_dict
dump_corridor = CORRIDOR_FORMAT.dumps
loads_corridor = CORRIDOR_FORMAT.loads
load_corridor = CORRIDOR_FORMAT.load
save_corridor = CORRIDOR_FORMAT.save


__all__ = [
    "CORRIDOR_FORMAT",
    "corridor_from_dict",
    "corridor_to_dict",
    "dump_corridor",
    "load_corridor",
    "loads_corridor",
    "save_corridor",
    "validate_corridor",
]
