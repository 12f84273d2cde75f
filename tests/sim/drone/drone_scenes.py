"""Small hand-built scenes shared by the simulator tests."""

from __future__ import annotations

import numpy as np

from dfm2.sim.drone.scenario import (
    ClutterSpec,
    HazardSpec,
    RackSpec,
    RobotSpec,
    Scenario,
    WorldSpec,
)

AISLE_Y_M = 5.0  # centre line of the 3 m aisle between the two racks
RACKS = (RackSpec((15.0, 3.0, 2.0), (30.0, 1.0, 4.0)), RackSpec((15.0, 7.0, 2.0), (30.0, 1.0, 4.0)))
DEFAULT_FAN = HazardSpec("fan", "industrial floor fan", (12.0, 3.5, 1.5), yaw_rad=np.pi / 2)
WEAK_VENT = HazardSpec(
    "vent", "floor air vent", (12.0, AISLE_Y_M, 0.0), strength_mps=2.0, size_m=0.6
)


def aisle(
    hazards=(),
    clutter=(),
    start=(1.0, AISLE_Y_M, 1.5),
    goal=(29.0, AISLE_Y_M, 1.5),
    time_limit_s: float = 30.0,
) -> Scenario:
    """One 3 m aisle between two racks, 30 m long, flown along +x at 1.5 m."""
    return Scenario(
        name="test-aisle",
        world=WorldSpec(size_m=(30.0, 10.0, 6.0), racks=RACKS),
        robot=RobotSpec(start_m=start, goal_m=goal),
        hazards=tuple(hazards),
        clutter=tuple(clutter),
        time_limit_s=time_limit_s,
    )


def box_ahead(distance_m: float) -> Scenario:
    """Open room with one labelled box whose near face is ``distance_m`` ahead of the
    camera of a drone at (2, 5, 1.5) facing +x (camera 0.1 m ahead of the body)."""
    face_x = 2.0 + 0.1 + distance_m
    box = ClutterSpec("test box", (face_x + 0.5, AISLE_Y_M, 1.5), (1.0, 1.0, 1.0))
    return Scenario(
        name="box-ahead",
        world=WorldSpec(size_m=(30.0, 10.0, 6.0), walls=False),
        robot=RobotSpec(start_m=(2.0, AISLE_Y_M, 1.5), goal_m=(2.0, 8.0, 1.5)),
        clutter=(box,),
    )
