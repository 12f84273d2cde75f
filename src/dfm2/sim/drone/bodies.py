"""The static boxes of a warehouse scenario (walls, racks, clutter, hazard housings),
in the order the world builder makes them, so box ``i`` is instance id ``i + 2``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dfm2.sim.core.world_builder import Box, LabelledBox, labelled_box
from dfm2.sim.drone.scenario import HazardSpec, Scenario

WALL_THICKNESS_M = 0.2


def hazard_body(h: HazardSpec) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(centre, size) of the object carrying a hazard's outlet.

    A fan's housing sits just behind its outlet plane; a vent grille is a flat box
    under its outlet; a window is a thin frame in the wall behind the opening.
    """
    px, py, pz = h.position_m
    if h.kind == "vent":
        size = h.body_size_m or (h.size_m, h.size_m, 0.2)
        return (px, py, pz - size[2] / 2.0), size
    depth = 0.35 if h.kind == "fan" else 0.1
    size = h.body_size_m or (depth, h.size_m, h.size_m)
    back = depth / 2.0 + 0.02
    return (px - back * np.cos(h.yaw_rad), py - back * np.sin(h.yaw_rad), pz), size


def scenario_box_groups(scenario: Scenario) -> list[list[LabelledBox]]:
    """The boxes in three groups: the four walls (with ``world.walls``), the racks, then
    clutter and hazard housings (what stands in front, drawn first)."""
    sx, sy, sz = scenario.world.size_m
    walls: list[LabelledBox] = []
    if scenario.world.walls:
        t = WALL_THICKNESS_M
        for center, size in (
            ((sx / 2, -t / 2, sz / 2), (sx + 2 * t, t, sz)),
            ((sx / 2, sy + t / 2, sz / 2), (sx + 2 * t, t, sz)),
            ((-t / 2, sy / 2, sz / 2), (t, sy, sz)),
            ((sx + t / 2, sy / 2, sz / 2), (t, sy, sz)),
        ):
            walls.append(labelled_box("wall", center, size, 0.0))
    racks = [labelled_box(r.label, r.center_m, r.size_m, r.yaw_rad) for r in scenario.world.racks]
    rest = [labelled_box(c.label, c.center_m, c.size_m, c.yaw_rad) for c in scenario.clutter]
    for h in scenario.hazards:
        center, size = hazard_body(h)
        rest.append(labelled_box(h.label, center, size, h.yaw_rad if h.kind != "vent" else 0.0))
    return [walls, racks, rest]


def scenario_boxes(scenario: Scenario) -> tuple[list[Box], list[str]]:
    """(center [m], size [m], yaw [rad]) of every static box and its label."""
    flat: Sequence[LabelledBox] = [b for group in scenario_box_groups(scenario) for b in group]
    return [box for _, box in flat], [label for label, _ in flat]
