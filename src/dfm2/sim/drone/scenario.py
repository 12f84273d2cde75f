"""Scenario description of a simulated mission: world, robot, camera, hazards, clutter.

Plain frozen dataclasses; reading, writing and validating TOML files lives in
:mod:`dfm2.sim.drone.scenario_io`, the seeded warehouse generator in
:mod:`dfm2.sim.drone.warehouse`. The schema is documented in ``docs/scenarios.md``.

Frames and units: world frame ENU, metres, radians; the floor is z = 0 and the
world occupies [0, size_x] × [0, size_y] × [0, size_z]. A yaw of 0 points along +x.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dfm2.sim.core.specs import CameraSpec, ClutterSpec, Vec2, Vec3

__all__ = [
    "HAZARD_KINDS",
    "AisleSpec",
    "CameraSpec",
    "ClutterSpec",
    "HazardSpec",
    "RackSpec",
    "RobotSpec",
    "Scenario",
    "Vec2",
    "Vec3",
    "WorldSpec",
]

HAZARD_KINDS = ("fan", "vent", "window")


@dataclass(frozen=True)
class RackSpec:
    """A storage rack: a solid box the drone must not touch.

    center_m: box centre; size_m: (length, depth, height) along its yaw / across / up.
    """

    center_m: Vec3
    size_m: Vec3
    yaw_rad: float = 0.0
    label: str = "storage rack"


@dataclass(frozen=True)
class AisleSpec:
    """A named aisle: the free corridor between two rack rows (metadata for planning
    and reports; the geometry that matters is the racks)."""

    name: str
    start_m: Vec2
    end_m: Vec2
    width_m: float


@dataclass(frozen=True)
class WorldSpec:
    """The building: bounds, racks, aisles and the open area (x0, y0, x1, y1) [m]."""

    size_m: Vec3 = (40.0, 30.0, 6.0)
    racks: tuple[RackSpec, ...] = ()
    aisles: tuple[AisleSpec, ...] = ()
    open_area_m: tuple[float, float, float, float] | None = None
    walls: bool = True


@dataclass(frozen=True)
class RobotSpec:
    """The quadrotor's mission.

    start_m, goal_m: positions [m]; start_yaw_rad: initial heading;
    max_speed_mps: speed limit for commands; radius_m: collision envelope used for
    crash detection and by planners (an Iris-class airframe, see docs/simulator.md).
    """

    start_m: Vec3
    goal_m: Vec3
    start_yaw_rad: float = 0.0
    max_speed_mps: float = 1.5
    radius_m: float = 0.25
    goal_tolerance_m: float = 0.5


@dataclass(frozen=True)
class HazardSpec:
    """A source of disturbance and the object it is attached to.

    kind: "fan" (jet along yaw), "vent" (vertical plume, upward from position),
    "window" (lateral inflow along yaw with gusts).
    label: natural-language label of the object ("industrial floor fan").
    position_m: centre of the outlet; yaw_rad: flow direction in the xy plane.
    strength_mps: outlet air speed; size_m: outlet diameter / width.
    gust_fraction, gust_period_s: window gusts, speed × (1 ± gust_fraction).
    body_size_m: size of the physical object carrying the outlet (None → derived).
    """

    kind: str
    label: str
    position_m: Vec3
    yaw_rad: float = 0.0
    strength_mps: float = 6.0
    size_m: float = 0.8
    gust_fraction: float = 0.0
    gust_period_s: float = 3.0
    body_size_m: Vec3 | None = None


@dataclass(frozen=True)
class Scenario:
    """Everything the simulator needs to build one mission."""

    name: str
    world: WorldSpec
    robot: RobotSpec
    camera: CameraSpec = field(default_factory=CameraSpec)
    hazards: tuple[HazardSpec, ...] = ()
    clutter: tuple[ClutterSpec, ...] = ()
    time_limit_s: float = 60.0
    seed: int | None = None
    stall_limit_s: float | None = None
