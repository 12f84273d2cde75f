"""A camera that ray-casts the world's boxes directly (``CameraSpec.backend = "raycast"``).

Every object of both embodiments' worlds is a yawed box and the floor is the plane
z = 0, so a frame needs no triangle rasteriser: one ray per pixel, tested against
the boxes inside the view frustum, nearest first, only over the pixels of each
box's projected outline and only where nothing nearer was hit already (occlusion
culling, pixel by pixel). The result has the conventions of the pybullet TinyRenderer path
(:func:`dfm2.sim.core.camera.render`, the reference in the tests):

* pixel (row v, column u) looks along the camera-frame ray ((u − cx)/fx, (v − cy)/fy, 1)
  with K from :func:`~dfm2.sim.core.camera.intrinsics`, where TinyRenderer samples;
* depth is along the optical axis [m]; +inf where nothing is hit within
  ``max_range_m`` or nearer than the near plane;
* labels are instance ids as :func:`~dfm2.sim.core.world_builder.instance_image`
  gives them (0 nothing, 1 floor, box i → i + 2);
* on equal depth the box drawn first by TinyRenderer wins (boxes of a later group
  are made, hence drawn, first; see :func:`~dfm2.sim.core.world_builder.build_world`),
  and an object wins over the floor under it;
* colour: the box's RGB times a Lambert shading fitted to TinyRenderer's
  (:class:`Shading`): the same picture within a few grey levels. Nothing in
  dfm2's loop reads colour for a decision; the VLM reasoners and the recordings
  see it.

The pixel loops are compiled with numba (:mod:`dfm2.sim.core.raycast_kernels`;
cached on disk, the first process of an installation compiles them in a few
seconds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.core.camera import NEAR_M, LabelledFrame, floor_depth, intrinsics
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.raycast_kernels import cast_boxes, compose
from dfm2.sim.core.specs import CameraSpec
from dfm2.sim.core.world_builder import label_color

FloatArray = NDArray[np.float64]
MIN_HALF_EXTENT_M = 5e-4  # build_world gives a zero-thickness box 1 mm of visual depth


@dataclass(frozen=True)
class Shading:
    """Flat Lambert shading of a face with outward unit normal n:
    colour = rgb · (ambient + diffuse · max(0, n · light) + underside · max(0, −n_z)),
    clipped to [0, 1].

    light: world ENU vector towards the light, scaled with its strength (it need
    not be a unit vector). The defaults take TinyRenderer's ambient and diffuse
    coefficients (0.6, 0.35) and a light vector fitted to the shading TinyRenderer
    gives the faces of the seed-1 warehouse, and an ``underside`` term for the faces
    looking down, which TinyRenderer lights 0.035 above its ambient level: within
    0.01 of its factor on every face (TinyRenderer adds a specular term and
    interpolates colour per vertex).
    """

    ambient: float = 0.6
    diffuse: float = 0.35
    light: tuple[float, float, float] = (-0.42, 0.25, 0.957)
    underside: float = 0.035

    def face_factors(self, yaws_rad: FloatArray) -> FloatArray:
        """(B, 6) shading factor of each box's faces −x, +x, −y, +y, −z, +z (box frame)."""
        lx, ly, lz = self.light
        c, s = np.cos(yaws_rad), np.sin(yaws_rad)
        # world normals of the box's local ±x (c, s, 0) and ±y (−s, c, 0) faces
        nx_dot = c * lx + s * ly
        ny_dot = -s * lx + c * ly
        dots = np.stack(
            [-nx_dot, nx_dot, -ny_dot, ny_dot, np.full_like(c, -lz), np.full_like(c, lz)], axis=1
        )
        factors = self.ambient + self.diffuse * np.maximum(dots, 0.0)
        factors[:, 4] += self.underside
        return factors

    def floor_factor(self) -> float:
        """Shading factor of the floor (normal +z)."""
        return self.ambient + self.diffuse * max(self.light[2], 0.0)


class BoxRayCaster:
    """Renders RGB-D + instance ids of a box world by ray casting (module docstring).

    boxes: the world's boxes (box i has instance id i + 2); rgb: (B, 3) colour of each
    box in [0, 1]; floor_rgb: the floor's colour in [0, 1] (default: the worlds' floor
    colour; None: no floor);
    floor_half_extent_m: the floor spans |x|, |y| ≤ this; background_rgb: colour of
    pixels that hit nothing (0–255); shading: see :class:`Shading`; draw_order: (B,) box
    indices in TinyRenderer's drawing order (:func:`~dfm2.sim.core.world_builder.draw_order`;
    it decides ties of equal depth; default: index order).
    """

    def __init__(
        self,
        boxes: BoxSet,
        rgb: NDArray[np.floating],
        floor_rgb: tuple[float, float, float] | None = label_color("floor")[:3],
        floor_half_extent_m: float = 100.0,
        background_rgb: tuple[int, int, int] = (255, 255, 255),
        shading: Shading | None = None,
        draw_order: NDArray[np.integer] | None = None,
    ) -> None:
        rgb = np.asarray(rgb, dtype=float)
        if rgb.shape != (len(boxes), 3):
            raise ValueError(f"rgb: expected shape ({len(boxes)}, 3), got {rgb.shape}")
        self.boxes = boxes
        self.shading = shading or Shading()
        half = np.maximum(0.5 * boxes.sizes_m, MIN_HALF_EXTENT_M)
        yaw = boxes.yaws_rad
        # (B, 8) centre, half extents, cos and sin of yaw: cast_boxes' ``geometry``
        self._geometry = np.column_stack([boxes.centers_m, half, np.cos(yaw), np.sin(yaw)])
        # (B, 6, 3) uint8 colour of each face, as TinyRenderer quantises (truncation)
        shaded = rgb[:, None, :] * self.shading.face_factors(boxes.yaws_rad)[:, :, None]
        self._face_rgb = (np.clip(shaded, 0.0, 1.0) * 255.0).astype(np.uint8)
        self._floor_rgb = None
        if floor_rgb is not None:
            f = np.clip(np.asarray(floor_rgb, float) * self.shading.floor_factor(), 0.0, 1.0)
            self._floor_rgb = (f * 255.0).astype(np.uint8)
        self.floor_half_extent_m = float(floor_half_extent_m)
        self.background_rgb = np.asarray(background_rgb, dtype=np.uint8)
        self._rank = np.arange(len(boxes)) if draw_order is None else _ranks(draw_order, len(boxes))

    def render(self, spec: CameraSpec, T_world_cam: FloatArray) -> LabelledFrame:
        """The frame of camera ``spec`` at pose T_world_cam (camera-to-world, OpenCV RDF)."""
        T = np.asarray(T_world_cam, dtype=float)
        K = intrinsics(spec)
        h, w = spec.height_px, spec.width_px
        far = float(spec.max_range_m)
        depth = np.full((h, w), np.inf)
        box = np.full((h, w), -1, dtype=np.int64)
        face = np.zeros((h, w), dtype=np.int64)
        pose = np.ascontiguousarray(T[:3, :4])
        lens = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], NEAR_M, far])
        cast_boxes(self._rank, self._geometry, pose, lens, depth, box, face)
        floor = self._floor_rgb is not None
        t_floor = floor_depth(K, T, (h, w), far, self.floor_half_extent_m) if floor else depth
        rgb = np.empty((h, w, 3), dtype=np.uint8)
        labels = np.empty((h, w), dtype=np.int32)
        depth32 = np.empty((h, w), dtype=np.float32)
        compose(
            depth,
            box,
            face,
            t_floor,
            floor,
            lens,
            self._face_rgb,
            self._floor_rgb if floor else self.background_rgb,
            self.background_rgb,
            rgb,
            labels,
            depth32,
        )
        return LabelledFrame(rgb, depth32, labels, K, T)


def _ranks(order: NDArray[np.integer], n: int) -> NDArray[np.int64]:
    """rank[i] = position of box i in ``order`` (a permutation of range(n))."""
    order = np.asarray(order, dtype=np.int64)
    if sorted(order.tolist()) != list(range(n)):
        raise ValueError(f"draw_order: expected a permutation of the {n} box indices")
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    return rank
