"""The small typed messages between a robot (simulated or real) and an agent.

An agent sees only these: a ROS node, a log replayer or another simulator can
produce them as well as :mod:`dfm2.sim`. Frames: world ENU [m], body FLU; camera
frames use OpenCV RDF (see :class:`dfm2.monitor.buffer.Frame`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2.monitor.buffer import Frame

__all__ = ["Frame", "LaserScan", "Observation", "RobotState", "VelocityCommand"]


@dataclass(frozen=True)
class RobotState:
    """Pose and twist of the robot at one instant.

    position_m: (3,) world ENU; velocity_mps: (3,) world frame; attitude_rpy_rad:
    (roll, pitch, yaw); angular_velocity_radps: (3,) body frame.
    pose_covariance: the state estimator's covariance of the pose it reports, (k, k)
    (the ground robot: k = 3 over (x [m], y [m], yaw [rad])); None when the backend
    reports ground truth (the drone simulator) or no covariance.
    """

    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    attitude_rpy_rad: NDArray[np.float64]
    angular_velocity_radps: NDArray[np.float64]
    pose_covariance: NDArray[np.float64] | None = None

    @property
    def yaw_rad(self) -> float:
        """Heading about +z [rad]."""
        return float(self.attitude_rpy_rad[2])


@dataclass(frozen=True)
class VelocityCommand:
    """World-frame velocity setpoint with yaw rate, as PX4 offboard mode takes it.

    vx_mps, vy_mps, vz_mps: world ENU [m/s]; yaw_rate_radps: about +z [rad/s].
    """

    vx_mps: float = 0.0
    vy_mps: float = 0.0
    vz_mps: float = 0.0
    yaw_rate_radps: float = 0.0

    def as_array(self) -> NDArray[np.float64]:
        """[vx, vy, vz, yaw_rate] (4,)."""
        return np.array([self.vx_mps, self.vy_mps, self.vz_mps, self.yaw_rate_radps])

    def validated(self, max_speed_mps: float) -> VelocityCommand:
        """The command with its horizontal speed clipped to ``max_speed_mps``;
        raises ``ValueError`` naming ``command`` on non-finite values."""
        v = self.as_array()
        if not np.all(np.isfinite(v)):
            raise ValueError(f"command: non-finite velocity command {self}")
        speed = float(np.hypot(v[0], v[1]))
        scale = 1.0 if speed <= max_speed_mps else max_speed_mps / speed
        vz = float(np.clip(v[2], -max_speed_mps, max_speed_mps))
        return VelocityCommand(v[0] * scale, v[1] * scale, vz, float(v[3]))


@dataclass(frozen=True)
class LaserScan:
    """A planar range scan, as ROS ``sensor_msgs/LaserScan``.

    ranges_m: (R,) [m], +inf where a beam returned nothing within max_range_m;
    angles_rad: (R,) beam angles in the robot frame (0 = forward, counter-clockwise);
    max_range_m: the sensor's range [m]; t_s: time of the scan [s].
    """

    ranges_m: NDArray[np.float64]
    angles_rad: NDArray[np.float64]
    max_range_m: float
    t_s: float = 0.0


@dataclass(frozen=True)
class Observation:
    """What the robot reports after each step.

    t_s: time since reset [s]; state: robot state; frame: a camera frame when one
    was captured this step, else None; done: the episode ended; crashed: it ended
    in a collision; outcome: "running", "goal", "crash", "out_of_bounds",
    "timeout" (or "lost" for the ground robot: it stopped where it believed the goal
    was, but was not there); info: extra, backend-specific facts, ground truth
    included (never needed by an agent); scan: a range scan when the robot has a
    range sensor, else None.
    """

    t_s: float
    state: RobotState
    frame: Frame | None = None
    done: bool = False
    crashed: bool = False
    outcome: str = "running"
    info: dict[str, Any] = field(default_factory=dict)
    scan: LaserScan | None = None
