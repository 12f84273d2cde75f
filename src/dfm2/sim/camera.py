"""The drone's RGB-D + semantic camera, rendered by pybullet's CPU renderer.

The camera sits ``forward_offset_m`` ahead of the body centre on a yaw-only gimbal
(roll and pitch of the airframe are stabilised away, as on most inspection drones),
tilted down by ``CameraSpec.pitch_down_deg``. Outputs per frame:

* rgb (H, W, 3) uint8;
* depth_m (H, W) float32: metric depth along the optical axis, converted from
  OpenGL's non-linear z-buffer, z = f·n / (f − (f − n)·zbuf); +inf where nothing
  is within ``max_range_m``;
* segmentation: pybullet's object-and-link mask, turned into per-pixel instance
  ids by the world (``dfm2.sim.world_builder.instance_image``; 0 = none) whose
  natural-language labels are in ``DroneWorld.label_names``;
* K (3, 3): pinhole intrinsics with square pixels, pixel centres at integer
  coordinates (OpenCV convention): fx = fy = (W/2)/tan(hfov/2), cx = (W−1)/2,
  cy = (H−1)/2;
* T_world_cam (4, 4): camera-to-world pose, camera frame OpenCV RDF.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.scenario import CameraSpec

NEAR_M = 0.05


@dataclass(frozen=True)
class CameraImages:
    """One rendered frame (see module docstring for conventions)."""

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    segmentation: NDArray[np.int64]  # pybullet object + (link + 1) << 24 per pixel, −1 = none
    K: NDArray[np.float64]
    T_world_cam: NDArray[np.float64]


def intrinsics(spec: CameraSpec) -> NDArray[np.float64]:
    """Pinhole K (3, 3) of a camera spec."""
    f = 0.5 * spec.width_px / np.tan(np.radians(spec.fov_deg) / 2.0)
    return np.array(
        [[f, 0.0, (spec.width_px - 1) / 2.0], [0.0, f, (spec.height_px - 1) / 2.0], [0.0, 0.0, 1.0]]
    )


def camera_pose(
    position_m: NDArray[np.float64], yaw_rad: float, spec: CameraSpec, forward_offset_m: float = 0.1
) -> NDArray[np.float64]:
    """T_world_cam (4, 4): OpenCV RDF camera on a yaw-only gimbal at the drone."""
    pitch = np.radians(spec.pitch_down_deg)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    heading = np.array([c, s, 0.0])
    forward = np.cos(pitch) * heading + np.array([0.0, 0.0, -np.sin(pitch)])
    right = np.array([s, -c, 0.0])
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = right, down, forward
    T[:3, 3] = np.asarray(position_m, dtype=float) + forward_offset_m * heading
    return T


def render(client: object, spec: CameraSpec, T_world_cam: NDArray[np.float64]) -> CameraImages:
    """Render RGB, depth and body ids from pybullet ``client`` at pose T_world_cam."""
    import pybullet as pb

    eye = T_world_cam[:3, 3]
    forward, down = T_world_cam[:3, 2], T_world_cam[:3, 1]
    view = pb.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), (-down).tolist())
    w, h = spec.width_px, spec.height_px
    fov_v = np.degrees(2.0 * np.arctan(np.tan(np.radians(spec.fov_deg) / 2.0) * h / w))
    far = float(spec.max_range_m)
    proj = pb.computeProjectionMatrixFOV(float(fov_v), w / h, NEAR_M, far)
    _, _, rgba, zbuf, seg = client.getCameraImage(  # type: ignore[attr-defined]
        w,
        h,
        viewMatrix=view,
        projectionMatrix=proj,
        renderer=pb.ER_TINY_RENDERER,
        flags=pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[..., :3].copy()
    zbuf = np.asarray(zbuf, dtype=np.float64).reshape(h, w)
    depth = far * NEAR_M / (far - (far - NEAR_M) * zbuf)
    depth = np.where(zbuf >= 1.0 - 1e-7, np.inf, depth).astype(np.float32)
    segmentation = np.asarray(seg, dtype=np.int64).reshape(h, w)
    return CameraImages(rgb, depth, segmentation, intrinsics(spec), T_world_cam)
