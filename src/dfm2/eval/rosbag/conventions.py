"""Topic names, message types and frame ids of a recorded mission (REP-103/105).

Frames: ``map`` (world, ENU, metres) → ``odom`` (identity here: the simulator's
odometry does not drift; a real robot's ``map → odom`` carries its drift) →
``base_link`` (body, x forward, y left, z up) → the camera's optical frame (OpenCV
RDF: x right, y down, z forward). Times are the simulator's clock (``t = 0`` at the
mission's start), as a ROS 2 system with ``use_sim_time`` sees them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF = "tf2_msgs/msg/TFMessage"
FLOAT64 = "std_msgs/msg/Float64"
STRING = "std_msgs/msg/String"


@dataclass(frozen=True)
class RosConventions:
    """Where each stream of a mission goes.

    Topics: ``odometry`` (Odometry at the control rate: pose in ``odom``, twist in
    ``base_link``, pose covariance where the robot's estimator gives one), ``setpoint``
    (PoseStamped at the control rate: the committed plan's position at that step —
    what the tracking error ν is measured against), ``image`` (Image, rgb8),
    ``depth`` (Image, 32FC1 depth along the optical axis [m]; REP-117: +inf where
    nothing returned, NaN where invalid),
    ``camera_info`` (CameraInfo, pinhole, no distortion), ``tf`` / ``tf_static``
    (TFMessage), ``theta`` (Float64, once: the calibrated threshold θ [m]),
    ``calibration`` (String, once: JSON of the whole calibration, θ and its noise
    statistics);
    ``truth_labels`` (Image, 32SC1 instance ids), ``truth_names`` (String, JSON
    ``{id: name}``, once), ``truth_boxes`` (String, JSON of the boxes, once) and
    ``truth_times`` (Float64 per frame: its capture time as the simulator's float,
    which a nanosecond stamp rounds; the simulated perception draws by it) carry
    the simulator's truth — for scoring, and for the simulated perception model when a
    simulator log is replayed with it; a real robot's log has none.
    """

    odometry: str = "/odom"
    setpoint: str = "/setpoint/pose"
    image: str = "/camera/color/image_raw"
    depth: str = "/camera/depth/image_raw"
    camera_info: str = "/camera/color/camera_info"
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    theta: str = "/dfm2/calibration/theta_m"
    calibration: str = "/dfm2/calibration/json"
    truth_labels: str = "/dfm2/truth/labels"
    truth_names: str = "/dfm2/truth/label_names"
    truth_boxes: str = "/dfm2/truth/boxes"
    truth_times: str = "/dfm2/truth/frame_time_s"
    map_frame: str = "map"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    camera_frame: str = "camera_color_optical_frame"

    def __post_init__(self) -> None:
        topics = [f.name for f in fields(self) if not f.name.endswith("_frame")]
        for name in topics:
            value = getattr(self, name)
            if not isinstance(value, str) or not value.startswith("/") or " " in value:
                raise ValueError(f"{name}: a ROS topic name starting with '/', got {value!r}")
        seen: dict[str, str] = {}
        for name in topics:
            other = seen.setdefault(getattr(self, name), name)
            if other != name:
                raise ValueError(f"{name}: topic {getattr(self, name)!r} is also {other}'s")
        for f in fields(self):
            if f.name.endswith("_frame") and not (getattr(self, f.name) or "").strip():
                raise ValueError(f"{f.name}: a frame id, got {getattr(self, f.name)!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able fields."""
        return {f.name: getattr(self, f.name) for f in fields(self)}
