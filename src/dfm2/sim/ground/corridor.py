"""Corridor scenarios for the wheeled robot (paper §VII): dataclasses and geometry.

A corridor is a centre-line polyline (≥ 2 waypoints, world ENU, metres) of constant
width with walls on both sides, end caps behind the start and beyond the goal and a
ceiling. Along it stand *surfaces* (hanging bedsheets, posters: thin boxes with a
texture level the visual-odometry model reads — 0 = textureless), *torches* (bright
IR sources with a beam cone) and ordinary labelled *objects* (fire extinguishers,
doors, bins: textured, reused :class:`~dfm2.sim.drone.scenario.ClutterSpec`). The camera is
the drone's :class:`~dfm2.sim.drone.scenario.CameraSpec`.

TOML reading, writing and validation: :mod:`dfm2.sim.ground.corridor_io`; the seeded
generator: :mod:`dfm2.sim.ground.corridor_gen`; the schema: ``docs/corridor.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.specs import CameraSpec, ClutterSpec, Vec2, Vec3

FloatArray = NDArray[np.float64]
WALL_THICKNESS_M = 0.2
CEILING_LABEL = "ceiling"


@dataclass(frozen=True)
class WaypointSpec:
    """One corner of the corridor's centre line: xy_m (x, y) [m]."""

    xy_m: Vec2


@dataclass(frozen=True)
class CorridorSpec:
    """The corridor: centre line, width [m], wall height [m], wall label."""

    waypoints: tuple[WaypointSpec, ...]
    width_m: float = 2.5
    wall_height_m: float = 2.2
    wall_label: str = "brick corridor wall"
    ceiling: bool = True


@dataclass(frozen=True)
class SurfaceSpec:
    """A thin surface hung on a wall or stood in the corridor (bedsheet, poster).

    center_m, size_m (length along yaw, thickness, height), yaw_rad: the box;
    texture: how many trackable features it shows, 0 (textureless sheet) … 1 (as
    textured as the walls); rgb: its colour (0–1 each) in the rendered image.
    """

    label: str
    center_m: Vec3
    size_m: Vec3
    yaw_rad: float = 0.0
    texture: float = 0.0
    rgb: Vec3 = (0.05, 0.05, 0.05)


@dataclass(frozen=True)
class TorchSpec:
    """A pocket torch: a bright IR source at position_m shining along yaw_rad.

    beam_half_angle_deg: half-angle of its beam cone; range_m: beyond this distance
    it no longer saturates the camera; intensity: 0 (off) … 1 (full saturation
    head-on at close range).
    """

    position_m: Vec3
    yaw_rad: float
    label: str = "pocket torch"
    beam_half_angle_deg: float = 25.0
    range_m: float = 6.0
    intensity: float = 1.0


@dataclass(frozen=True)
class GroundRobotSpec:
    """The differential-drive robot and its mission (a unicycle on the floor).

    start_xy_m, start_yaw_rad, goal_xy_m: the mission; width_m: its width (collision
    disc of radius width/2); max_speed_mps, max_yaw_rate_radps: velocity limits;
    max_accel_mps2, max_yaw_accel_radps2: acceleration limits; goal_tolerance_m: the
    mission ends when the robot *believes* (estimated pose) it is this close to the
    goal; max_goal_error_m: it counts as reached when it truly is within this;
    camera_height_m, camera_forward_m: camera mount; laser_height_m: range-sensor plane.
    """

    start_xy_m: Vec2
    goal_xy_m: Vec2
    start_yaw_rad: float = 0.0
    width_m: float = 0.4
    max_speed_mps: float = 0.6
    max_yaw_rate_radps: float = 1.2
    max_accel_mps2: float = 0.8
    max_yaw_accel_radps2: float = 2.5
    goal_tolerance_m: float = 0.4
    max_goal_error_m: float = 1.0
    camera_height_m: float = 0.5
    camera_forward_m: float = 0.15
    laser_height_m: float = 0.3


@dataclass(frozen=True)
class LaserSpec:
    """The planar range sensor: n_beams over fov_deg centred ahead, up to max_range_m."""

    n_beams: int = 121
    fov_deg: float = 270.0
    max_range_m: float = 8.0


@dataclass(frozen=True)
class CorridorScenario:
    """Everything the ground world needs for one corridor mission."""

    name: str
    corridor: CorridorSpec
    robot: GroundRobotSpec
    camera: CameraSpec = field(default_factory=lambda: CameraSpec(160, 120, 90.0, 10.0, 12.0))
    laser: LaserSpec = field(default_factory=LaserSpec)
    surfaces: tuple[SurfaceSpec, ...] = ()
    torches: tuple[TorchSpec, ...] = ()
    objects: tuple[ClutterSpec, ...] = ()
    time_limit_s: float = 120.0
    seed: int | None = None


# ---------------------------------------------------------------------------- geometry
def centerline(corridor: CorridorSpec) -> FloatArray:
    """(K, 2) centre-line waypoints [m]."""
    return np.array([w.xy_m for w in corridor.waypoints], dtype=float).reshape(-1, 2)


def distance_to_centerline(corridor: CorridorSpec, points_xy: FloatArray) -> FloatArray:
    """(N,) distance [m] of (N, 2) points to the centre-line polyline."""
    P = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    C = centerline(corridor)
    a, b = C[:-1], C[1:]  # (S, 2)
    ab = b - a
    t = np.einsum("nsk,sk->ns", P[:, None] - a[None], ab) / np.maximum(
        np.einsum("sk,sk->s", ab, ab), 1e-12
    )
    t = np.clip(t, 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(P[:, None] - q, axis=2).min(axis=1)


def arc_length(corridor: CorridorSpec) -> float:
    """Length of the centre line [m]."""
    return float(np.linalg.norm(np.diff(centerline(corridor), axis=0), axis=1).sum())


def _offset_corners(C: FloatArray, offset: float) -> FloatArray:
    """(K, 2) corners of the polyline C offset by ``offset`` to its left (miter joins)."""
    d = np.diff(C, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    n = np.stack([-d[:, 1], d[:, 0]], axis=1)  # left normals (S, 2)
    out = [C[0] + offset * n[0]]
    for k in range(1, len(C) - 1):  # a handful of corners
        m = n[k - 1] + n[k]
        m /= np.linalg.norm(m)
        out.append(C[k] + offset / max(float(m @ n[k]), 0.2) * m)
    out.append(C[-1] + offset * n[-1])
    return np.array(out)


def wall_boxes(corridor: CorridorSpec) -> list[tuple[Vec3, Vec3, float]]:
    """(center, size, yaw) of the side walls (one box per side per segment) and the two
    end caps, their inner faces on the corridor's edges; world ENU [m]."""
    C = centerline(corridor)
    t, h, half = WALL_THICKNESS_M, corridor.wall_height_m, corridor.width_m / 2.0
    boxes: list[tuple[Vec3, Vec3, float]] = []
    for side in (1.0, -1.0):
        M = _offset_corners(C, side * (half + t / 2.0))
        for k in range(len(C) - 1):
            a, b = M[k], M[k + 1]
            d = b - a
            length = float(np.linalg.norm(d)) + t
            yaw = float(np.arctan2(d[1], d[0]))
            c = (a + b) / 2.0
            boxes.append(((float(c[0]), float(c[1]), h / 2.0), (length, t, h), yaw))
    for end, nxt in ((C[0], C[1]), (C[-1], C[-2])):
        d = (end - nxt) / np.linalg.norm(end - nxt)
        c = end + d * t / 2.0
        yaw = float(np.arctan2(d[1], d[0]))
        size = (t, corridor.width_m + 2 * t, h)
        boxes.append(((float(c[0]), float(c[1]), h / 2.0), size, yaw))
    return boxes


def ceiling_box(corridor: CorridorSpec) -> tuple[Vec3, Vec3, float]:
    """(center, size, yaw) of a ceiling slab over the corridor's bounding box [m]."""
    C = centerline(corridor)
    pad = corridor.width_m / 2.0 + WALL_THICKNESS_M
    lo, hi = C.min(axis=0) - pad, C.max(axis=0) + pad
    c = (lo + hi) / 2.0
    t = WALL_THICKNESS_M
    return (
        (float(c[0]), float(c[1]), corridor.wall_height_m + t / 2.0),
        (float(hi[0] - lo[0]), float(hi[1] - lo[1]), t),
        0.0,
    )


def torch_body(torch: TorchSpec) -> tuple[Vec3, Vec3, float]:
    """(center, size, yaw) of a torch's body: 0.15 m long, its lens at position_m."""
    px, py, pz = torch.position_m
    c, s = np.cos(torch.yaw_rad), np.sin(torch.yaw_rad)
    back = 0.075
    return ((px - back * c, py - back * s, pz), (0.15, 0.05, 0.05), float(torch.yaw_rad))


@dataclass(frozen=True)
class CorridorGeometry:
    """Solid boxes of a corridor scenario and what each is.

    boxes: every solid box (walls, caps, surfaces, torch bodies, objects), the robot's
    collision and range-sensor geometry; labels: each box's label; texture: each box's
    texture level in [0, 1]; kinds: "wall", "surface", "torch" or "object".
    """

    boxes: BoxSet
    labels: tuple[str, ...]
    texture: FloatArray
    kinds: tuple[str, ...]


def corridor_geometry(scenario: CorridorScenario) -> CorridorGeometry:
    """The solid boxes of ``scenario`` (the ceiling is not among them: the robot and its
    range sensor stay far below it)."""
    items: list[tuple[tuple[Vec3, Vec3, float], str, float, str]] = []
    for box in wall_boxes(scenario.corridor):
        items.append((box, scenario.corridor.wall_label, 1.0, "wall"))
    for s in scenario.surfaces:
        items.append(((s.center_m, s.size_m, s.yaw_rad), s.label, float(s.texture), "surface"))
    for tr in scenario.torches:
        items.append((torch_body(tr), tr.label, 1.0, "torch"))
    for o in scenario.objects:
        items.append(((o.center_m, o.size_m, o.yaw_rad), o.label, 1.0, "object"))
    return CorridorGeometry(
        boxes=BoxSet.from_boxes([it[0] for it in items]),
        labels=tuple(it[1] for it in items),
        texture=np.array([it[2] for it in items], dtype=float),
        kinds=tuple(it[3] for it in items),
    )
