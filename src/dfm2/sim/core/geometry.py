"""Vectorised geometry of yawed boxes: distances from points to every box at once.

Used for crash detection (collision envelope of the drone against racks, objects
and walls), for scenario validation (a hazard inside a rack, a start in collision)
and by the warehouse generator. Frames: world ENU, metres; a box is yawed about +z.

The worlds ask for one point's distances several times per control step, so
:meth:`BoxSet.signed_distance` and :meth:`BoxSet.nearest` run compiled
(:mod:`dfm2.sim.core.box_kernels`, the same numbers as the NumPy formulation
kept beside them) where numba is installed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2.sim.core import box_kernels

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BoxSet:
    """B boxes: centres (B, 3) [m], full sizes (B, 3) [m], yaws (B,) [rad]."""

    centers_m: FloatArray
    sizes_m: FloatArray
    yaws_rad: FloatArray

    @classmethod
    def from_boxes(cls, boxes: Sequence[tuple[ArrayLike, ArrayLike, float]]) -> BoxSet:
        """Build from (center, size, yaw) triples; an empty sequence gives B = 0."""
        if not boxes:
            return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
        c = np.array([b[0] for b in boxes], dtype=float).reshape(-1, 3)
        s = np.array([b[1] for b in boxes], dtype=float).reshape(-1, 3)
        y = np.array([b[2] for b in boxes], dtype=float).reshape(-1)
        return cls(c, s, y)

    def __len__(self) -> int:
        return len(self.centers_m)

    def subset(self, indices: ArrayLike) -> BoxSet:
        """The boxes at ``indices`` (in that order)."""
        idx = np.asarray(indices, dtype=np.int64)
        return BoxSet(self.centers_m[idx], self.sizes_m[idx], self.yaws_rad[idx])

    @cached_property
    def _frames(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Contiguous centres (B, 3), cos and sin of the yaws (B,), half sizes (B, 3)."""
        c = np.ascontiguousarray(self.centers_m, dtype=np.float64)
        half = np.ascontiguousarray(0.5 * np.asarray(self.sizes_m, dtype=np.float64))
        return c, np.cos(self.yaws_rad), np.sin(self.yaws_rad), half

    def signed_distance(self, points_m: ArrayLike) -> FloatArray:
        """Signed distance (N, B) [m] from each point to each box (< 0 inside)."""
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        if len(self) == 0:
            return np.full((len(p), 0), np.inf)
        if box_kernels.signed_distance is None:
            return self._signed_distance_numpy(p)
        return box_kernels.signed_distance(np.ascontiguousarray(p), *self._frames)

    def _signed_distance_numpy(self, p: FloatArray) -> FloatArray:
        """:meth:`signed_distance` as NumPy array operations over (N, B, 3)."""
        delta = p[:, None, :] - self.centers_m[None, :, :]  # (N, B, 3)
        c, s = np.cos(self.yaws_rad), np.sin(self.yaws_rad)
        local = np.stack(
            [
                c * delta[..., 0] + s * delta[..., 1],
                -s * delta[..., 0] + c * delta[..., 1],
                delta[..., 2],
            ],
            axis=-1,
        )
        q = np.abs(local) - 0.5 * self.sizes_m[None, :, :]
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(q.max(axis=-1), 0.0)
        return outside + inside

    def ray_hit_distance(
        self, origins_m: ArrayLike, directions: ArrayLike, min_distance_m: float = 0.05
    ) -> FloatArray:
        """Distance (R,) along each ray to the first box it enters (inf if none).

        Slab test in each box's frame; boxes that contain a ray's origin, or that it
        would enter within ``min_distance_m``, are ignored (a window in its wall).
        """
        o = np.asarray(origins_m, dtype=float).reshape(-1, 3)
        u = np.asarray(directions, dtype=float).reshape(-1, 3)
        u = u / np.linalg.norm(u, axis=1, keepdims=True)
        if len(self) == 0:
            return np.full(len(o), np.inf)
        c, s = np.cos(self.yaws_rad), np.sin(self.yaws_rad)
        rel = o[:, None, :] - self.centers_m[None, :, :]  # (R, B, 3) in world axes
        r = np.stack(
            [c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1], rel[..., 2]],
            axis=-1,
        )
        d = np.stack(
            [
                c * u[:, None, 0] + s * u[:, None, 1],
                -s * u[:, None, 0] + c * u[:, None, 1],
                np.broadcast_to(u[:, None, 2], (len(u), len(self))),
            ],
            axis=-1,
        )
        half = 0.5 * self.sizes_m[None, :, :]
        moving = d != 0.0
        safe = np.where(moving, d, 1.0)
        t1, t2 = (-half - r) / safe, (half - r) / safe
        inside_slab = np.abs(r) <= half
        t_lo = np.where(moving, np.minimum(t1, t2), np.where(inside_slab, -np.inf, np.inf))
        t_hi = np.where(moving, np.maximum(t1, t2), np.where(inside_slab, np.inf, -np.inf))
        t_near, t_far = t_lo.max(axis=-1), t_hi.min(axis=-1)
        hit = (t_near <= t_far) & (t_near >= min_distance_m)
        return np.where(hit, t_near, np.inf).min(axis=1)

    def nearest(self, points_m: ArrayLike) -> tuple[FloatArray, NDArray[np.int64]]:
        """Distance (N,) to the nearest box and its index (N,) (−1 and inf if B = 0)."""
        p = np.asarray(points_m, dtype=float).reshape(-1, 3)
        if len(self) == 0:
            return np.full(len(p), np.inf), np.full(len(p), -1, dtype=np.int64)
        if box_kernels.nearest is not None:
            return box_kernels.nearest(np.ascontiguousarray(p), *self._frames)
        d = self._signed_distance_numpy(p)
        idx = np.argmin(d, axis=1)
        return d[np.arange(len(d)), idx], idx

    def corners_xy(self) -> FloatArray:
        """(B, 4, 2) footprint corners in the xy plane [m] (for plots)."""
        half = 0.5 * self.sizes_m[:, :2]
        signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)
        local = signs[None] * half[:, None, :]
        c, s = np.cos(self.yaws_rad)[:, None], np.sin(self.yaws_rad)[:, None]
        x = c * local[..., 0] - s * local[..., 1]
        y = s * local[..., 0] + c * local[..., 1]
        return np.stack([x, y], axis=-1) + self.centers_m[:, None, :2]
