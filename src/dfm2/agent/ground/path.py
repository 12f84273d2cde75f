"""The learned field as an artificial potential on the wheeled robot's path (§VII).

The DWA is myopic: it compares 2 s arcs that all aim at the same look-ahead point on
the reference, so a potential felt only along those arcs (the DWA's own hazard term)
barely changes *where* the robot turns. Artificial-potential-field (APF) waypoint
repulsion reshapes the reference instead: every interior corner W_k of the mission's
reference polyline moves down the potential's gradient by an amount that saturates
with the inflation predicted there,

    W_k ← W_k − m · (1 − exp(−U(W_k) / (s θ))) · ∇U(W_k) / ‖∇U(W_k)‖,

with U the method's hazard term (the learned covariance-inflation fields above their
floors, sampled on the :class:`~dfm2.planning.grid_cost.GridHazardCost` around the
robot), θ the calibrated threshold, m = ``max_shift_m`` and s = ``scale``: a corner
where the fields predict s · θ of inflation moves 63 % of m (s = 0.5; measured on
seeds 1–10 with a carried library: degradation time 13.2 s, against 13.8 s with
s = 1 and 15.5 s for the plain DWA). (A move proportional to
the gradient itself was measured to be either negligible — fields weakened by online
refinement — or so large that the robot stalled against the walls once the fields
were strong; the saturating move is bounded whatever the field's magnitude.) A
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
    """scale: predicted inflation (in θ) at which a corner moves 63 % of the way;
    max_shift_m: largest corner move [m]; clearance_m: a moved corner keeps this far
    from laser returns [m]; spacing_m: the reshaped reference is densified to this
    spacing [m]."""

    scale: float = 0.5
    max_shift_m: float = 1.1
    clearance_m: float = 0.6
    spacing_m: float = 0.5

    def __post_init__(self) -> None:
        for name in ("scale", "max_shift_m", "clearance_m", "spacing_m"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be finite and > 0, got {v!r}")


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
    grad = grid.gradient(inner)
    norm = np.linalg.norm(grad, axis=1, keepdims=True)
    u = grid.cost(np.column_stack([inner, np.full(len(inner), grid.height_m)]))
    size = config.max_shift_m * (
        1.0 - np.exp(-np.maximum(u, 0.0) / (config.scale * max(theta, 1e-12)))
    )
    step = np.where(norm > 1e-12, -grad / np.maximum(norm, 1e-12), 0.0) * size[:, None]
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
