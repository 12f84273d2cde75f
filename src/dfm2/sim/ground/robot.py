"""The differential-drive robot: unicycle kinematics with limits, and its range sensor.

Kinematics (no physics: a wheeled robot on a flat floor at walking speeds follows its
velocity commands closely). State (x, y, yaw) [m, m, rad] world ENU and body speeds
(v, ω) [m/s, rad/s]. Each step of ``dt_s`` the commanded (v, ω) is clipped to the
velocity limits, the actual (v, ω) moves toward it by at most the acceleration limits
× dt, and the pose is integrated exactly along the arc (constant v, ω over the step):

    yaw' = yaw + ω dt,  x' = x + v (sin yaw' − sin yaw) / ω,  y' = y − v (cos yaw' − cos yaw) / ω

(the straight-line limit for |ω| < 1e-9).

Range sensor: ``n_beams`` rays over ``fov_deg`` centred on the heading, in the
horizontal plane at ``laser_height_m``, cast against the corridor's boxes with
:meth:`dfm2.sim.core.geometry.BoxSet.ray_hit_distance`; ranges beyond ``max_range_m`` read
+inf (no return), as a laser scanner reports them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import as_float_array, check_positive
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.ground.corridor import GroundRobotSpec, LaserSpec

FloatArray = NDArray[np.float64]


@dataclass
class UnicycleState:
    """Pose (x, y, yaw) [m, m, rad] and body speeds v [m/s], ω [rad/s]."""

    x_m: float
    y_m: float
    yaw_rad: float
    v_mps: float = 0.0
    w_radps: float = 0.0

    @property
    def pose(self) -> FloatArray:
        """(3,) [x, y, yaw]."""
        return np.array([self.x_m, self.y_m, self.yaw_rad])


def wrap_angle(a: FloatArray | float) -> FloatArray | float:
    """Angle(s) wrapped to (−π, π]."""
    return np.arctan2(np.sin(a), np.cos(a))


def unicycle_step(
    state: UnicycleState, v_cmd_mps: float, w_cmd_radps: float, dt_s: float, spec: GroundRobotSpec
) -> UnicycleState:
    """The state after ``dt_s`` under a (v, ω) command with the spec's limits."""
    cmd = as_float_array([v_cmd_mps, w_cmd_radps], "command")
    dt = check_positive(dt_s, "dt_s")
    v_target = float(np.clip(cmd[0], -spec.max_speed_mps, spec.max_speed_mps))
    w_target = float(np.clip(cmd[1], -spec.max_yaw_rate_radps, spec.max_yaw_rate_radps))
    dv = float(np.clip(v_target - state.v_mps, -spec.max_accel_mps2 * dt, spec.max_accel_mps2 * dt))
    a_w = spec.max_yaw_accel_radps2 * dt
    dw = float(np.clip(w_target - state.w_radps, -a_w, a_w))
    v, w = state.v_mps + dv, state.w_radps + dw
    yaw0 = state.yaw_rad
    yaw1 = yaw0 + w * dt
    if abs(w) < 1e-9:
        x = state.x_m + v * dt * np.cos(yaw0)
        y = state.y_m + v * dt * np.sin(yaw0)
    else:
        x = state.x_m + v * (np.sin(yaw1) - np.sin(yaw0)) / w
        y = state.y_m - v * (np.cos(yaw1) - np.cos(yaw0)) / w
    return UnicycleState(float(x), float(y), float(wrap_angle(yaw1)), v, w)


def beam_angles(laser: LaserSpec) -> FloatArray:
    """(R,) beam angles [rad] relative to the heading, counter-clockwise, centred."""
    half = np.radians(laser.fov_deg) / 2.0
    if laser.fov_deg >= 360.0:
        return np.linspace(-np.pi, np.pi, laser.n_beams, endpoint=False)
    return np.linspace(-half, half, laser.n_beams)


def laser_scan(
    boxes: BoxSet, pose_xy_yaw: FloatArray, laser: LaserSpec, height_m: float
) -> FloatArray:
    """(R,) ranges [m] of a planar scan from pose (x, y, yaw); +inf beyond max range.

    All beams against all boxes in one call (R × B slab tests)."""
    p = as_float_array(pose_xy_yaw, "pose_xy_yaw", ndim=1, last_dim=3)
    a = p[2] + beam_angles(laser)
    dirs = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    origins = np.broadcast_to(np.array([p[0], p[1], float(height_m)]), dirs.shape)
    r = boxes.ray_hit_distance(origins, dirs, min_distance_m=0.0)
    return np.where(r <= laser.max_range_m, r, np.inf)


def footprint_clearance(boxes: BoxSet, xy_m: FloatArray, height_m: float) -> tuple[float, int]:
    """(distance [m] from the robot centre (x, y) at ``height_m`` to the nearest box,
    index of that box); (inf, −1) with no boxes."""
    xy = as_float_array(xy_m, "xy_m", ndim=1, last_dim=2)
    d, idx = boxes.nearest([[xy[0], xy[1], float(height_m)]])
    return float(d[0]), int(idx[0])
