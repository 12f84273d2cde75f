"""dfm2's observations as ROS 2 messages (the ``rosbags`` type store, ROS 2 Humble
definitions), serialised as CDR.

Conversions only; which topic gets what is :class:`~dfm2.eval.rosbag.conventions.RosConventions`'
business and writing the bag :class:`~dfm2.eval.rosbag.record.MissionRecorder`'s.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from dfm2.types import RobotState

# (x, y, z, roll, pitch, yaw) rows of ROS's 6×6 pose covariance that a 3×3 covariance
# over (x, y, yaw) fills (the ground robot's estimator)
_PLANAR_AXES = (0, 1, 5)
_ENCODINGS = {
    (3, np.dtype(np.uint8)): "rgb8",
    (2, np.dtype(np.float32)): "32FC1",
    (2, np.dtype(np.int32)): "32SC1",
}  # (ndim, dtype) → sensor_msgs/Image encoding


def stamp_ns(t_s: float) -> int:
    """Nanoseconds of a time [s] (the bag's and the headers' clock)."""
    if not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"t_s: a finite time ≥ 0 [s], got {t_s!r}")
    return round(float(t_s) * 1e9)


def base_pose(state: RobotState) -> NDArray[np.float64]:
    """(4, 4) base_link-to-world pose of a robot state (attitude: roll, pitch, yaw
    about the fixed x, y, z axes, i.e. R = Rz(yaw) Ry(pitch) Rx(roll))."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", np.asarray(state.attitude_rpy_rad, float)).as_matrix()
    T[:3, 3] = np.asarray(state.position_m, float)
    return T


def pose_covariance_6x6(cov: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """ROS's row-major 6×6 pose covariance (x, y, z, roll, pitch, yaw) of an
    estimator's k×k covariance: 6×6 as is, 3×3 over (x, y, yaw), None: zeros."""
    out = np.zeros((6, 6))
    if cov is None:
        return out
    c = np.asarray(cov, dtype=float)
    if c.shape == (6, 6):
        return c.copy()
    if c.shape == (3, 3):
        out[np.ix_(_PLANAR_AXES, _PLANAR_AXES)] = c
        return out
    raise ValueError(f"pose_covariance: shape (3, 3) or (6, 6), got {c.shape}")


class RosMessages:
    """Builds and serialises the messages of a recording (one type store)."""

    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(Stores.ROS2_HUMBLE)
        self.types = self.store.types

    def serialize(self, msg: Any) -> bytes:
        """CDR bytes of a message."""
        return bytes(self.store.serialize_cdr(msg, msg.__msgtype__))

    # ------------------------------------------------------------ building blocks
    def header(self, t_s: float, frame_id: str) -> Any:
        sec, nanosec = divmod(stamp_ns(t_s), 10**9)
        time = self.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
        return self.types["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)

    def _pose(self, T: NDArray[np.float64]) -> Any:
        g = self.types
        x, y, z = (float(v) for v in T[:3, 3])
        qx, qy, qz, qw = (float(v) for v in Rotation.from_matrix(T[:3, :3]).as_quat())
        return g["geometry_msgs/msg/Pose"](
            position=g["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=g["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        )

    def _vector(self, v: Sequence[float]) -> Any:
        x, y, z = (float(a) for a in v)
        return self.types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    # ------------------------------------------------------------------ messages
    def odometry(self, t_s: float, state: RobotState, frame_id: str, child_frame_id: str) -> Any:
        """Pose in ``frame_id``, twist in ``child_frame_id`` (REP-105)."""
        g = self.types
        T = base_pose(state)
        v_body = T[:3, :3].T @ np.asarray(state.velocity_mps, float)
        twist = g["geometry_msgs/msg/Twist"](
            linear=self._vector(v_body), angular=self._vector(state.angular_velocity_radps)
        )
        cov = pose_covariance_6x6(state.pose_covariance).ravel()
        return g["nav_msgs/msg/Odometry"](
            header=self.header(t_s, frame_id),
            child_frame_id=child_frame_id,
            pose=g["geometry_msgs/msg/PoseWithCovariance"](pose=self._pose(T), covariance=cov),
            twist=g["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )

    def pose_stamped(self, t_s: float, position_m: NDArray[np.float64], frame_id: str) -> Any:
        """A position (orientation: identity — the setpoint prescribes none)."""
        T = np.eye(4)
        T[:3, 3] = np.asarray(position_m, dtype=float)
        return self.types["geometry_msgs/msg/PoseStamped"](
            header=self.header(t_s, frame_id), pose=self._pose(T)
        )

    def image(self, t_s: float, array: NDArray[Any], frame_id: str) -> Any:
        """rgb8 for (H, W, 3) uint8, 32FC1 for (H, W) float32, 32SC1 for (H, W) int32."""
        a = np.ascontiguousarray(array)
        encoding = _ENCODINGS.get((a.ndim, a.dtype))
        if encoding is None or (a.ndim == 3 and a.shape[2] != 3):
            raise ValueError(
                f"image: (H, W, 3) uint8, (H, W) float32 or (H, W) int32, got {a.shape} {a.dtype}"
            )
        H, W = a.shape[:2]
        return self.types["sensor_msgs/msg/Image"](
            header=self.header(t_s, frame_id),
            height=H,
            width=W,
            encoding=encoding,
            is_bigendian=0,
            step=a.strides[0],
            data=a.view(np.uint8).reshape(-1),
        )

    def camera_info(
        self, t_s: float, K: NDArray[np.float64], shape: tuple[int, int], frame_id: str
    ) -> Any:
        """Pinhole intrinsics ``K`` (3, 3) of an (H, W) image, no distortion."""
        g = self.types
        K = np.asarray(K, dtype=float)
        P = np.zeros((3, 4))
        P[:, :3] = K
        return g["sensor_msgs/msg/CameraInfo"](
            header=self.header(t_s, frame_id),
            height=int(shape[0]),
            width=int(shape[1]),
            distortion_model="plumb_bob",
            d=np.zeros(5),
            k=K.ravel(),
            r=np.eye(3).ravel(),
            p=P.ravel(),
            binning_x=0,
            binning_y=0,
            roi=g["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
            ),
        )

    def transforms(self, items: Sequence[tuple[float, str, str, NDArray[np.float64]]]) -> Any:
        """A TFMessage of (t_s, parent frame, child frame, child-to-parent (4, 4))."""
        g = self.types
        out = []
        for t_s, parent, child, T in items:
            pose = self._pose(np.asarray(T, dtype=float))
            p = pose.position
            out.append(
                g["geometry_msgs/msg/TransformStamped"](
                    header=self.header(t_s, parent),
                    child_frame_id=child,
                    transform=g["geometry_msgs/msg/Transform"](
                        translation=self._vector((p.x, p.y, p.z)), rotation=pose.orientation
                    ),
                )
            )
        return g["tf2_msgs/msg/TFMessage"](transforms=out)

    def float64(self, value: float) -> Any:
        return self.types["std_msgs/msg/Float64"](data=float(value))

    def json_string(self, value: Mapping[Any, Any]) -> Any:
        return self.types["std_msgs/msg/String"](data=json.dumps(value))  # key order kept
