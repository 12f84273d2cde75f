"""Spec dataclasses every embodiment's scenarios share: vectors, the camera and
passive labelled boxes. World frame ENU, metres, radians."""

from __future__ import annotations

from dataclasses import dataclass

Vec3 = tuple[float, float, float]
Vec2 = tuple[float, float]
CAMERA_BACKENDS = ("raycast", "tinyrenderer")  # CameraSpec.backend; dfm2.sim.core.cameras


@dataclass(frozen=True)
class CameraSpec:
    """Forward-looking RGB-D + semantic camera rigidly mounted on the robot.

    width_px × height_px image, horizontal field of view fov_deg, rate_hz frames per
    second, depth valid up to max_range_m, tilted down by pitch_down_deg; backend:
    how frames are drawn, ``"raycast"`` (rays against the world's boxes, the fast
    default) or ``"tinyrenderer"`` (pybullet's rasteriser, the reference); see
    :mod:`dfm2.sim.core.cameras`.
    """

    width_px: int = 240
    height_px: int = 180
    fov_deg: float = 90.0
    rate_hz: float = 10.0
    max_range_m: float = 20.0
    pitch_down_deg: float = 0.0
    backend: str = "raycast"


@dataclass(frozen=True)
class ClutterSpec:
    """A passive object: a labelled box on a rack or the floor.

    decoy: looks dangerous (a parked forklift, a switched-off fan) but is harmless.
    """

    label: str
    center_m: Vec3
    size_m: Vec3
    yaw_rad: float = 0.0
    decoy: bool = False
