"""The learned field as an artificial potential on the wheeled robot's path (§VII).

The DWA is myopic: it compares 2 s arcs that all aim at the same look-ahead point on
the reference, so a potential felt only along those arcs (the DWA's own hazard term)
barely changes *where* the robot turns. Classic artificial-potential-field (APF)
waypoint repulsion reshapes the reference instead: every interior corner W_k of the
mission's reference polyline moves down the potential's gradient,

    W_k ← W_k − gain · ∇U(W_k) / θ,   |Δ| ≤ ``max_shift_m``,

with U the method's hazard term (the learned covariance-inflation fields above their
floors, sampled on the :class:`~dfm2.planning.grid_cost.GridHazardCost` around the
robot) and θ the calibrated threshold (so ``gain`` is in m² per unit of ν/θ per m). A
corner whose move would bring it within ``clearance_m`` of a laser return is moved
half as far (up to four times). Start and goal stay fixed; where no field predicts
inflation the reference is unchanged, so a method without learned fields drives
exactly like the plain DWA. Measured on the corridor trials: a turn whose outer wall
carries a bedsheet has its corner pulled toward the inner corner, the robot turns
earlier and tighter and sees less of the sheet (docs/corridor.md).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from dfm2.planning.grid_cost import GridHazardCost

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ApfConfig:
    """gain_m2: repulsion gain [m² per (ν/θ) per m]; max_shift_m: largest corner move
    [m]; clearance_m: a moved corner keeps this far from laser returns [m];
    spacing_m: the reshaped reference is densified to this spacing [m]."""

    gain_m2: float = 1.0
    max_shift_m: float = 1.1
    clearance_m: float = 0.6
    spacing_m: float = 0.5

    def __post_init__(self) -> None:
        for name in ("max_shift_m", "clearance_m", "spacing_m"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be finite and > 0, got {v!r}")
        if not (np.isfinite(self.gain_m2) and self.gain_m2 >= 0):
            raise ValueError(f"gain_m2: must be finite and >= 0, got {self.gain_m2!r}")


def densify(P: FloatArray, spacing_m: float) -> FloatArray:
    """(K, 2) points along the polyline P (W, 2) at most ``spacing_m`` apart (corners kept)."""
    out = [P[:1]]
    for a, b in itertools.pairwise(P):  # a handful of segments
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing_m)), 1)
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


def repel_corners(
    waypoints_xy: FloatArray,
    grid: GridHazardCost,
    theta: float,
    obstacles_xy: FloatArray,
    config: ApfConfig,
) -> FloatArray:
    """(W, 2) the reference (W, 2) [m] with its interior corners repelled (module
    docstring); obstacles_xy (M, 2) laser returns [m], world frame."""
    W = np.asarray(waypoints_xy, dtype=float).copy()
    if len(W) < 3:
        return W
    inner = W[1:-1]
    step = -config.gain_m2 * grid.gradient(inner) / max(float(theta), 1e-12)
    norm = np.linalg.norm(step, axis=1, keepdims=True)
    step *= np.minimum(1.0, config.max_shift_m / np.maximum(norm, 1e-12))
    obs = np.asarray(obstacles_xy, dtype=float).reshape(-1, 2)
    if len(obs):
        tree = cKDTree(obs)
        for _ in range(4):  # back off corners that would end up against a wall
            close = tree.query(inner + step)[0] < config.clearance_m
            if not np.any(close):
                break
            step[close] *= 0.5
    W[1:-1] = inner + step
    return W
