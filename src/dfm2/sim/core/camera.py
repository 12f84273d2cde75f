"""The drone's RGB-D + semantic camera, rendered by pybullet's CPU renderer.

The camera sits ``forward_offset_m`` ahead of the body centre on a yaw-only gimbal
(roll and pitch of the airframe are stabilised away, as on most inspection drones),
tilted down by ``CameraSpec.pitch_down_deg``. Outputs per frame:

* rgb (H, W, 3) uint8;
* depth_m (H, W) float32: metric depth along the optical axis, converted from
  OpenGL's non-linear z-buffer, z = f·n / (f − (f − n)·zbuf); +inf where nothing
  is within ``max_range_m``;
* segmentation: pybullet's object-and-link mask, turned into per-pixel instance
  ids by the world (``dfm2.sim.core.world_builder.instance_image``; 0 = none) whose
  natural-language labels are in ``DroneWorld.label_names``;
* K (3, 3): pinhole intrinsics with square pixels, pixel centres at integer
  coordinates (OpenCV convention): fx = fy = (W/2)/tan(hfov/2), cx = W/2,
  cy = H/2 − 1 — where TinyRenderer samples its pixels (it rasterises pixel
  column i at NDC x = 2i/W − 1 and flips the image rows), half a pixel off the
  image centre (W−1)/2, (H−1)/2;
* T_world_cam (4, 4): camera-to-world pose, camera frame OpenCV RDF.

pybullet's CPU renderer spends its time scanning the screen-space bounding box of
every triangle in front of the camera and shading the pixels that pass its depth
test, whether or not a nearer object later covers them. :class:`ViewCuller` finds
the boxes that cannot cover a single pixel of a frame (outside the view frustum,
beyond ``max_range_m``, or hidden behind one large box such as a rack) so that the
world can hide them for that frame; the image is the same as a full render.
The floor plane, which fills half of most frames and is drawn before everything
that stands on it, can be taken out of the renderer and drawn in closed form
(:class:`FloorPlane`): a ray–plane intersection per pixel, composited by depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.specs import CameraSpec

NEAR_M = 0.05
_CORNER_SIGNS = np.array(
    [[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)]
)


@dataclass(frozen=True)
class CameraImages:
    """One rendered frame (see module docstring for conventions)."""

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    segmentation: NDArray[np.int64]  # pybullet object + (link + 1) << 24 per pixel, −1 = none
    K: NDArray[np.float64]
    T_world_cam: NDArray[np.float64]


@dataclass(frozen=True)
class LabelledFrame:
    """One frame with its instance ids: rgb (H, W, 3) uint8; depth_m (H, W) float32
    (+inf: no return); labels (H, W) int32; K (3, 3); T_world_cam (4, 4)."""

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    labels: NDArray[np.int32]
    K: NDArray[np.float64]
    T_world_cam: NDArray[np.float64]


@dataclass(frozen=True)
class FloorPlane:
    """The floor z = 0, drawn by :func:`render` in closed form instead of by pybullet.

    body: pybullet id of the floor (its pixels get segmentation value ``body``, as
    pybullet gives a base link); rgb: its colour as TinyRenderer shades it (a flat,
    untextured plane has one colour); half_extent_m: it spans |x|, |y| ≤ this
    (pybullet_data's plane100). Made by :func:`take_over_floor`.
    """

    body: int
    rgb: tuple[int, int, int]
    half_extent_m: float = 100.0


def intrinsics(spec: CameraSpec) -> NDArray[np.float64]:
    """Pinhole K (3, 3) of a camera spec (principal point where TinyRenderer samples)."""
    f = 0.5 * spec.width_px / np.tan(np.radians(spec.fov_deg) / 2.0)
    return np.array(
        [[f, 0.0, spec.width_px / 2.0], [0.0, f, spec.height_px / 2.0 - 1.0], [0.0, 0.0, 1.0]]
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


def render(
    client: object,
    spec: CameraSpec,
    T_world_cam: NDArray[np.float64],
    floor: FloorPlane | None = None,
) -> CameraImages:
    """Render RGB, depth and body ids from pybullet ``client`` at pose T_world_cam.

    With ``floor`` (whose pybullet visual :func:`take_over_floor` has hidden), the
    floor is composited in closed form where it is nearer than what pybullet drew;
    on a tie (a face lying on the floor, such as a vent grille) the object wins.
    """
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
    K = intrinsics(spec)
    if floor is not None:
        _composite_floor(floor, K, T_world_cam, far, rgb, depth, segmentation)
    return CameraImages(rgb, depth, segmentation, K, T_world_cam)


def _composite_floor(
    floor: FloorPlane,
    K: NDArray[np.float64],
    T_world_cam: NDArray[np.float64],
    far_m: float,
    rgb: NDArray[np.uint8],
    depth: NDArray[np.float32],
    segmentation: NDArray[np.int64],
) -> None:
    """Draw the plane z = 0 into the images (in place) where it is the nearest surface."""
    t = floor_depth(K, T_world_cam, depth.shape, far_m, floor.half_extent_m)
    wins = (t >= NEAR_M) & (t <= far_m) & (t * (1.0 + 1e-5) < depth)
    depth[wins] = t[wins]
    rgb[wins] = floor.rgb
    segmentation[wins] = floor.body


def floor_depth(
    K: NDArray[np.float64],
    T_world_cam: NDArray[np.float64],
    shape_hw: tuple[int, int],
    far_m: float,
    half_extent_m: float,
) -> NDArray[np.float64]:
    """(H, W) depth along the optical axis [m] at which each pixel's ray meets the floor
    z = 0 inside |x|, |y| ≤ half_extent_m; +inf where it does not (looking up, from
    below the plane, or past its edge)."""
    h, w = shape_hw
    height = float(T_world_cam[2, 3])
    if height <= 0.0:  # the plane is one-sided: nothing of it shows from below
        return np.full((h, w), np.inf)
    xn = (np.arange(w) - K[0, 2]) / K[0, 0]  # (W,) ray x / z in the camera frame
    yn = (np.arange(h) - K[1, 2]) / K[1, 1]  # (H,)
    R = T_world_cam[:3, :3]
    # world z of the ray (xn, yn, 1): separable in columns and rows
    dz = R[2, 0] * xn[None, :] + (R[2, 1] * yn + R[2, 2])[:, None]  # (H, W)
    with np.errstate(divide="ignore"):
        t = np.where(dz < 0.0, -height / dz, np.inf)
    reach = far_m * np.sqrt(1.0 + np.abs(xn).max() ** 2 + np.abs(yn).max() ** 2)
    if np.abs(T_world_cam[:2, 3]).max() + reach > half_extent_m:  # near the plane's edge
        for axis in range(2):
            coord = T_world_cam[axis, 3] + t * (
                R[axis, 0] * xn[None, :] + (R[axis, 1] * yn + R[axis, 2])[:, None]
            )
            t = np.where(np.abs(coord) <= half_extent_m, t, np.inf)
    return t


def take_over_floor(
    client: object, body: int, obstacles: BoxSet, half_extent_m: float = 100.0
) -> FloorPlane | None:
    """Measure the colour TinyRenderer gives floor plane ``body`` and hide its visual.

    The colour is read from a 2×2 image looking straight down at a spot of the floor
    at least 1 m from every box in ``obstacles``; None (and the plane left as it
    is) if no such spot is found or the image is not plain floor.
    """
    import pybullet as pb

    spots = [(0.0, 0.0)] + [
        (sx * 0.9 * half_extent_m, sy * 0.9 * half_extent_m) for sx in (-1, 1) for sy in (-1, 1)
    ]
    for x, y in spots:
        if len(obstacles) and obstacles.signed_distance([[x, y, 0.5]]).min() < 1.0:
            continue
        view = pb.computeViewMatrix([x, y, 0.5], [x, y, 0.0], [1.0, 0.0, 0.0])
        proj = pb.computeProjectionMatrixFOV(2.0, 1.0, NEAR_M, 1.0)
        _, _, rgba, _, seg = client.getCameraImage(  # type: ignore[attr-defined]
            2, 2, viewMatrix=view, projectionMatrix=proj, renderer=pb.ER_TINY_RENDERER
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(4, 4)[:, :3]
        if not (np.asarray(seg).reshape(-1) == body).all() or (rgb != rgb[0]).any():
            return None
        rgba_now = client.getVisualShapeData(body)[0][7]  # type: ignore[attr-defined]
        client.changeVisualShape(body, -1, rgbaColor=[*rgba_now[:3], 0.0])  # type: ignore[attr-defined]
        return FloorPlane(int(body), tuple(int(v) for v in rgb[0]), half_extent_m)
    return None


def box_corners(boxes: BoxSet) -> NDArray[np.float64]:
    """(B, 8, 3) corners [m], world frame, of yawed boxes."""
    local = _CORNER_SIGNS[None] * (0.5 * boxes.sizes_m)[:, None, :]
    c, s = np.cos(boxes.yaws_rad)[:, None], np.sin(boxes.yaws_rad)[:, None]
    x = c * local[..., 0] - s * local[..., 1]
    y = s * local[..., 0] + c * local[..., 1]
    return np.stack([x, y, local[..., 2]], axis=-1) + boxes.centers_m[:, None, :]


class ViewCuller:
    """Which of a world's boxes can cover a pixel of a frame (conservative).

    A box is culled when all 8 of its corners lie on the outer side of one plane of
    the view frustum (near plane ``NEAR_M``, far plane ``max_range_m``, the four
    sides), or in the shadow of one occluder. Occluders are the boxes whose middle
    dimension is at least ``min_occluder_size_m`` (racks, walls), shrunk by
    ``margin_m`` on every side. The shadow of a convex box seen from a point is
    convex, so a box whose corners all lie in it is wholly hidden; rasterisation
    samples pixel centres, so the occluder covers every pixel the hidden box would
    have. An occluder closer to the camera than the frustum's near-plane reach is
    not used (its near-clipped part could leave a hole).
    """

    def __init__(
        self, boxes: BoxSet, min_occluder_size_m: float = 1.0, margin_m: float = 0.02
    ) -> None:
        self.boxes = boxes
        self._corners = np.ascontiguousarray(box_corners(boxes).transpose(1, 0, 2))  # (8, B, 3)
        middle = np.sort(boxes.sizes_m, axis=1)[:, 1] if len(boxes) else np.zeros(0)
        half = 0.5 * boxes.sizes_m - margin_m
        self.occluders = np.flatnonzero((middle >= min_occluder_size_m) & (half > 0).all(axis=1))
        self._occ = boxes.subset(self.occluders)
        self._occ_half = half[self.occluders]  # (O, 3)
        self._cos, self._sin = np.cos(self._occ.yaws_rad), np.sin(self._occ.yaws_rad)
        self._occ_slot = np.full(len(boxes), -1, dtype=np.int64)
        self._occ_slot[self.occluders] = np.arange(len(self.occluders))

    def visible(self, spec: CameraSpec, T_world_cam: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(B,) True for the boxes that may show in the frame of ``spec`` at T_world_cam."""
        eye = np.asarray(T_world_cam[:3, 3], dtype=float)
        cam = (self._corners - eye) @ T_world_cam[:3, :3]  # (8, B, 3) camera RDF
        x, y, z = cam[..., 0], cam[..., 1], cam[..., 2]
        tx = 1.01 * np.tan(np.radians(spec.fov_deg) / 2.0)  # 1 % slack: pixel rounding
        ty = tx * spec.height_px / spec.width_px
        out = (z < NEAR_M).all(axis=0) | (z > float(spec.max_range_m) + 0.01).all(axis=0)
        for side in (x - tx * z, -x - tx * z, y - ty * z, -y - ty * z):
            out |= (side > 0.0).all(axis=0)
        visible = ~out
        # occluders that render wherever a ray enters them: in view, beyond near reach
        reach = NEAR_M * np.sqrt(1.0 + tx**2 + ty**2) + 0.01
        dist = self._occ.signed_distance(eye[None, :])[0]
        use = np.flatnonzero(visible[self.occluders] & (dist >= reach))
        cand = np.flatnonzero(visible)
        if len(use) and len(cand):
            hidden = self._in_shadow(eye, cand, use)  # (C, U)
            hidden &= self._occ_slot[cand][:, None] != use[None, :]  # a box never hides itself
            visible[cand[hidden.any(axis=1)]] = False
        return visible

    def _in_shadow(
        self, eye: NDArray[np.float64], cand: NDArray[np.int64], use: NDArray[np.int64]
    ) -> NDArray[np.bool_]:
        """(C, U): every segment from ``eye`` to a corner of box ``cand[c]`` enters
        shrunk occluder ``use[u]`` (slab test in the occluder's frame)."""
        seg = self._corners[:, cand, :].reshape(-1, 3) - eye  # (8C, 3) eye → corner
        c, s = self._cos[use], self._sin[use]
        rel = eye[None, :] - self._occ.centers_m[use]  # (U, 3)
        p0 = (c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2])
        d = (
            np.outer(seg[:, 0], c) + np.outer(seg[:, 1], s),
            np.outer(seg[:, 1], c) - np.outer(seg[:, 0], s),
            np.broadcast_to(seg[:, 2:3], (len(seg), len(use))),
        )
        t_in = t_out = None
        with np.errstate(divide="ignore", invalid="ignore"):
            for axis in range(3):
                h = self._occ_half[use, axis]
                inv = 1.0 / d[axis]
                t1, t2 = (-h - p0[axis]) * inv, (h - p0[axis]) * inv
                lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
                t_in = lo if t_in is None else np.maximum(t_in, lo)  # NaN stays NaN
                t_out = hi if t_out is None else np.minimum(t_out, hi)
            hit = (t_in <= t_out) & (t_in > 0.0) & (t_in <= 1.0)  # NaN → False
        return hit.reshape(8, len(cand), len(use)).all(axis=0)
