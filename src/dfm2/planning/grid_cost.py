"""A hazard term sampled once on a horizontal grid and interpolated: a fast stand-in for
an expensive :class:`~dfm2.planning.base.HazardCost` on a planar robot.

The DWA evaluates ≈ 4 000 points per control tick; a learned field over a few hundred
cause voxels costs N × V kernel evaluations per point, ≈ 150 ms a tick. A planar robot
only ever asks at one height (``DWAConfig.hazard_height_m``), so
:class:`GridHazardCost` evaluates the wrapped term once on a square grid around the
robot at that height (G² points, one batch) and answers by bilinear interpolation
(exact at the grid nodes; between them the error is second order in ``cell_m``, far
below a field's length scale). A cell next to an ``inf`` node is ``inf`` (keep-outs
stay hard). Points off the grid or at another height are passed to the wrapped term.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2._checks import as_float_array, check_positive
from dfm2.planning.base import HazardCost

FloatArray = NDArray[np.float64]


class GridHazardCost:
    """``base`` sampled on a (G, G) grid of ``cell_m`` centred on ``center_xy`` (2,)
    [m] spanning ±``half_size_m``, at height ``height_m`` [m] (module docstring);
    ``cap``: grid values above it are clipped to it (points off the grid are not)."""

    def __init__(
        self,
        base: HazardCost,
        center_xy: ArrayLike,
        height_m: float,
        half_size_m: float = 4.0,
        cell_m: float = 0.1,
        cap: float | None = None,
    ) -> None:
        if not isinstance(base, HazardCost):
            raise ValueError(f"base: has no cost(points) method ({base!r})")
        c = as_float_array(center_xy, "center_xy", ndim=1, last_dim=2)
        self.base = base
        self.height_m = float(as_float_array(height_m, "height_m", ndim=0))
        self.cell_m = check_positive(cell_m, "cell_m")
        half = check_positive(half_size_m, "half_size_m")
        n = max(int(np.ceil(2 * half / self.cell_m)), 1) + 1
        self.origin_xy = c - half
        self.n = n
        g = self.origin_xy[None, :] + self.cell_m * np.stack(
            np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), axis=-1
        ).reshape(-1, 2)
        pts = np.column_stack([g, np.full(len(g), self.height_m)])
        self.values = np.asarray(base.cost(pts), dtype=float).reshape(n, n)  # [ix, iy]
        if cap is not None:  # a bounded potential: one very strong field cannot freeze a planner
            self.values = np.minimum(self.values, check_positive(cap, "cap"))
        self.center_xy = c
        finite = np.where(np.isfinite(self.values), self.values, 0.0)
        self._grad = np.stack(np.gradient(finite, self.cell_m), axis=-1)  # (n, n, 2) per m

    def covers(self, xy: ArrayLike, margin_m: float = 0.0) -> bool:
        """Whether the point (2,) [m] lies on the grid at least ``margin_m`` from its edge."""
        p = as_float_array(xy, "xy", ndim=1, last_dim=2)
        lo, hi = self.origin_xy + margin_m, self.origin_xy + (self.n - 1) * self.cell_m - margin_m
        return bool(np.all(p >= lo) and np.all(p <= hi))

    def gradient(self, xy: ArrayLike) -> FloatArray:
        """(N, 2) gradient [cost per m] at (N, 2) points [m] (bilinear in the grid's
        central differences; 0 off the grid; ``inf`` nodes count as 0)."""
        P = as_float_array(xy, "xy", ndim=2, last_dim=2)
        u = (P - self.origin_xy) / self.cell_m
        on = np.all(u >= 0.0, axis=1) & np.all(u <= self.n - 1, axis=1)
        out = np.zeros((len(P), 2))
        if np.any(on):
            i0 = np.minimum(np.floor(u[on]).astype(int), self.n - 2)
            f = u[on] - i0
            g = self._grad
            out[on] = (
                ((1 - f[:, 0]) * (1 - f[:, 1]))[:, None] * g[i0[:, 0], i0[:, 1]]
                + (f[:, 0] * (1 - f[:, 1]))[:, None] * g[i0[:, 0] + 1, i0[:, 1]]
                + ((1 - f[:, 0]) * f[:, 1])[:, None] * g[i0[:, 0], i0[:, 1] + 1]
                + (f[:, 0] * f[:, 1])[:, None] * g[i0[:, 0] + 1, i0[:, 1] + 1]
            )
        return out

    def cost(self, points: ArrayLike) -> FloatArray:
        """Cost of (..., 3) points [m]: interpolated on the grid, else the base term's."""
        X = as_float_array(points, "points", last_dim=3)
        shape = X.shape[:-1]
        P = X.reshape(-1, 3)
        u = (P[:, :2] - self.origin_xy) / self.cell_m  # grid coordinates
        on = (
            np.all(u >= 0.0, axis=1)
            & np.all(u <= self.n - 1, axis=1)
            & (np.abs(P[:, 2] - self.height_m) < 1e-6)
        )
        out = np.empty(len(P))
        if np.any(on):
            uo = u[on]
            i0 = np.minimum(np.floor(uo).astype(int), self.n - 2)
            f = uo - i0
            v = self.values
            corners = np.stack(
                [
                    v[i0[:, 0], i0[:, 1]],
                    v[i0[:, 0] + 1, i0[:, 1]],
                    v[i0[:, 0], i0[:, 1] + 1],
                    v[i0[:, 0] + 1, i0[:, 1] + 1],
                ],
                axis=1,
            )
            w = np.stack(
                [
                    (1 - f[:, 0]) * (1 - f[:, 1]),
                    f[:, 0] * (1 - f[:, 1]),
                    (1 - f[:, 0]) * f[:, 1],
                    f[:, 0] * f[:, 1],
                ],
                axis=1,
            )
            hard = np.isinf(corners).any(axis=1)
            finite = np.where(np.isinf(corners), 0.0, corners)
            out[on] = np.where(hard, np.inf, np.sum(w * finite, axis=1))
        if np.any(~on):
            out[~on] = np.asarray(self.base.cost(P[~on]), dtype=float).reshape(-1)
        return out.reshape(shape)
