"""Small :class:`~dfm2.planning.base.ObstacleDistance` implementations: known boxes
and point sets. Handy for tests, benchmarks and worlds whose geometry is given;
the robot's own map is :class:`dfm2.mapping.OccupancyMap`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from dfm2._checks import as_points, check_positive

FloatArray = NDArray[np.float64]

__all__ = ["BoxObstacles", "PointObstacles"]


class BoxObstacles:
    """Axis-aligned boxes given by corners lo_m, hi_m (B, 3) [m, world ENU]."""

    def __init__(self, lo_m: ArrayLike, hi_m: ArrayLike) -> None:
        self.lo_m = as_points(lo_m, "lo_m", min_rows=0)
        self.hi_m = as_points(hi_m, "hi_m", min_rows=0)
        if self.lo_m.shape != self.hi_m.shape:
            raise ValueError(f"hi_m: shape {self.hi_m.shape} differs from lo_m {self.lo_m.shape}")
        if np.any(self.hi_m < self.lo_m):
            raise ValueError("hi_m: every corner must be >= lo_m")

    def distance_to_nearest(self, points: ArrayLike) -> FloatArray:
        """(N,) distance [m] from (N, 3) points to the nearest box surface, 0 inside
        a box, ``inf`` without boxes. O(N·B)."""
        X = as_points(points, "points", min_rows=0)
        if len(self.lo_m) == 0:
            return np.full(len(X), np.inf)
        gap = np.maximum(self.lo_m[None] - X[:, None], X[:, None] - self.hi_m[None])  # (N, B, 3)
        return np.linalg.norm(np.maximum(gap, 0.0), axis=2).min(axis=1)


class PointObstacles:
    """Occupied points (M, 3) [m, world ENU] (e.g. voxel centres) behind a cKDTree."""

    def __init__(self, points_m: ArrayLike) -> None:
        self.points_m = as_points(points_m, "points_m", min_rows=0)
        self._tree = cKDTree(self.points_m) if len(self.points_m) else None

    def distance_to_nearest(self, points: ArrayLike) -> FloatArray:
        """(N,) distance [m] from (N, 3) points to the nearest occupied point; ``inf``
        when there is none."""
        X = as_points(points, "points", min_rows=0)
        if self._tree is None:
            return np.full(len(X), np.inf)
        return self._tree.query(X, k=1)[0]

    def distance_to_nearest_below(self, points: ArrayLike, bound_m: float) -> FloatArray:
        """(N,) the distance [m] to the nearest occupied point where it is below
        ``bound_m`` [m] (> 0), ``inf`` elsewhere (a bounded, cheaper search)."""
        X = as_points(points, "points", min_rows=0)
        b = check_positive(bound_m, "bound_m")
        if self._tree is None:
            return np.full(len(X), np.inf)
        return self._tree.query(X, k=1, distance_upper_bound=b)[0]
