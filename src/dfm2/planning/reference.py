"""The global reference path the local planner follows: straight segments between waypoints."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2._checks import as_float_array

FloatArray = NDArray[np.float64]

__all__ = ["ReferencePath"]


class ReferencePath:
    """A polyline through (W, 3) waypoints [m, world ENU], W ≥ 2, parametrised by
    arc length s ∈ [0, length_m] [m] from the first waypoint.

    Consecutive duplicate waypoints are dropped (they add no segment); a path of
    zero total length is refused. :meth:`closest` projects onto every segment at
    once, O(N·S) for N points and S segments, and takes the nearest — on a path
    that passes close to itself the projection may jump between passes unless it
    is restricted to a stretch of arc length (``s_range_m``).
    """

    def __init__(self, waypoints_m: ArrayLike) -> None:
        W = as_float_array(waypoints_m, "waypoints_m", ndim=2, last_dim=3, min_rows=2)
        keep = np.r_[True, np.linalg.norm(np.diff(W, axis=0), axis=1) > 1e-9]
        W = W[keep]
        if len(W) < 2:
            raise ValueError("waypoints_m: all waypoints coincide; the path has zero length")
        self.waypoints_m: FloatArray = W
        self._seg = np.diff(W, axis=0)  # (S, 3)
        self._seg_len = np.linalg.norm(self._seg, axis=1)  # (S,)
        self._dir = self._seg / self._seg_len[:, None]
        self._s0 = np.r_[0.0, np.cumsum(self._seg_len)[:-1]]  # (S,) arc length at each start

    @property
    def length_m(self) -> float:
        """Total arc length [m]."""
        return float(self._s0[-1] + self._seg_len[-1])

    @property
    def goal_m(self) -> FloatArray:
        """(3,) the last waypoint [m]."""
        return self.waypoints_m[-1].copy()

    def closest(
        self, points: ArrayLike, s_range_m: tuple[float, float] | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Arc length [m] of the nearest path point and the distance [m] to it, for
        points of shape (..., 3) (e.g. (N, 3) or (P, T, 3)); both of shape (...).

        ``s_range_m`` = (s_lo, s_hi) restricts the search to that stretch of the
        path. The planner passes the arc lengths a rollout can reach, so a sample
        that cuts a corner is not credited with the progress of the path beyond it.
        """
        X = as_float_array(points, "points", last_dim=3)
        lo, hi = 0.0, self.length_m
        if s_range_m is not None:
            lo, hi = (float(v) for v in s_range_m)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise ValueError(f"s_range_m: need finite s_lo <= s_hi, got {s_range_m!r}")
            lo, hi = min(max(lo, 0.0), self.length_m), min(max(hi, 0.0), self.length_m)
        lead = X.shape[:-1]
        cols = np.ascontiguousarray(X.reshape(-1, 3).T)  # (3, N): one coordinate at a time
        # the part of each segment inside [lo, hi], as offsets along it (empty: u_hi < u_lo)
        u_lo = np.clip(lo - self._s0, 0.0, self._seg_len)[:, None]
        u_hi = np.clip(hi - self._s0, 0.0, self._seg_len)[:, None]
        outside = (self._s0 > hi) | (self._s0 + self._seg_len < lo)
        start, ax = self.waypoints_m[:-1], self._dir
        rel = [cols[k] - start[:, k, None] for k in range(3)]  # (S, N) each
        u = rel[0] * ax[:, 0, None]
        for k in (1, 2):
            u += rel[k] * ax[:, k, None]
        np.clip(u, u_lo, u_hi, out=u)  # (S, N) offset of the foot along each segment
        d2 = np.zeros_like(u)
        for k in range(3):
            foot = rel[k] - u * ax[:, k, None]
            foot *= foot
            d2 += foot
        d2[outside] = np.inf
        j = np.argmin(d2, axis=0)
        rows = np.arange(cols.shape[1])
        s = self._s0[j] + u[j, rows]
        return s.reshape(lead), np.sqrt(d2[j, rows]).reshape(lead)

    def _segment_of(self, s_m: ArrayLike) -> tuple[NDArray[np.int64], FloatArray]:
        s = np.clip(as_float_array(s_m, "s_m"), 0.0, self.length_m)
        j = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, len(self._s0) - 1)
        return j, s - self._s0[j]

    def point_at(self, s_m: ArrayLike) -> FloatArray:
        """Path point(s) [m] at arc length(s) ``s_m`` [m] (clipped to the path):
        (3,) for a scalar, (..., 3) for an array."""
        j, u = self._segment_of(s_m)
        return self.waypoints_m[j] + u[..., None] * self._dir[j]

    def tangent_at(self, s_m: ArrayLike) -> FloatArray:
        """Unit direction(s) of travel at arc length(s) ``s_m`` [m]: (3,) or (..., 3)."""
        j, _ = self._segment_of(s_m)
        return self._dir[j].copy()

    def __repr__(self) -> str:
        return f"ReferencePath(W={len(self.waypoints_m)}, length={self.length_m:.2f} m)"
