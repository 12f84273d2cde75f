"""Cost and feasibility of every primitive of a rollout at once (the DROAN-GL cost).

For the future samples k = 1 … T−1 of each primitive (t = 0 is the robot itself):

* **collision** — infeasible if any sample's obstacle distance is below
  ``robot_radius_m + safety_margin_m``. A robot already closer than that (pushed
  there by a disturbance) may still take any primitive that never brings it
  closer than it already is: the limit is min(radius + margin, clearance now).
* **altitude** — infeasible if a sample leaves [min, max] altitude, again unless
  the robot is already outside and the primitive does not make it worse.
* **hazard forbidden** — infeasible if the hazard term is ``inf`` at a sample.
* **deviation** [m] — mean distance of the samples to the reference path.
* **progress** — −(s_end − s_now) / (max speed · horizon): arc length gained
  along the reference by the last sample, normalised so full speed along the path
  scores −1.

  Both project the samples only onto the stretch of path within arc length
  s_now ± R, R the farthest any sample gets from the robot: on a straight path
  this changes nothing (projection is 1-Lipschitz), at a corner it stops a
  primitive that cuts across from earning the progress of the next leg.
* **smoothness** — ‖u_p(0) − u_prev‖ / max speed: how much the primitive's first
  setpoint differs from the setpoint being flown (the committed plan's, or the
  robot's velocity when there is none).
* **hazard** — mean of the hazard term over the samples (signal units) and, with
  ``hazard_lookahead_m`` > 0, over ``LOOKAHEAD_SAMPLES`` points on the segment that
  continues from the last sample parallel to the reference for that distance
  (at the library's top speed, keeping the primitive's final climb rate, within
  the altitude band) — the exposure still to come if the robot keeps its offset. Without
  it, stopping short of a hazard on the path scores less exposure than passing
  it, and a robot can wait in front of it for good; continuing *parallel* (not
  back to the reference) keeps a climb over a jet or a pass on its far side
  counted as what it is.
* **squeeze** [m] — only for hazard terms that *displace* the robot (a field of
  tracking error: its value at x is how far the robot is expected to be pushed
  there, ``hazard.displaces_m = True``): how far that push could carry the robot
  inside its collision envelope, the mean over samples of (push(x) − room(x))⁺
  with room(x) = clearance(x) − the collision limit (the mean, not the max: every
  primitive shares its first samples). A cross-aisle jet pushes toward the
  far rack: dodging to the far side lowers the push but leaves no room for it,
  so this term prefers passing where the push has room (or above the jet).

total = w_deviation·deviation + w_progress·progress + w_smoothness·smoothness
+ w_hazard·hazard + w_squeeze·squeeze (``inf`` where hazard-forbidden).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.planning.base import PlanningScene
from dfm2.planning.clearance import sample_clearance
from dfm2.planning.primitives import Rollout

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = ["CostTable", "CostWeights", "Feasibility", "check_feasibility", "evaluate_rollout"]

TERMS = ("deviation", "progress", "smoothness", "hazard", "squeeze")
LOOKAHEAD_SAMPLES = 6


@dataclass(frozen=True)
class CostWeights:
    """Weights and limits the cost evaluation needs (see TrajectoryLibraryConfig)."""

    clearance_m: float
    min_altitude_m: float
    max_altitude_m: float
    w_deviation: float
    w_progress: float
    w_smoothness: float
    w_hazard: float
    w_squeeze: float = 0.0
    hazard_lookahead_m: float = 0.0


@dataclass(frozen=True)
class CostTable:
    """Per-primitive results, all (P,).

    collision, altitude, forbidden: infeasibility reasons; feasible: none of them;
    min_clearance_m: smallest obstacle distance over the samples [m] (exact below
        the collision limit, a lower bound above it);
    deviation, progress, smoothness, hazard, squeeze: unweighted terms; total:
    weighted sum.
    """

    collision: BoolArray
    altitude: BoolArray
    forbidden: BoolArray
    min_clearance_m: FloatArray
    deviation: FloatArray
    progress: FloatArray
    smoothness: FloatArray
    hazard: FloatArray
    squeeze: FloatArray
    total: FloatArray

    @property
    def feasible(self) -> BoolArray:
        """(P,) no collision, within altitude bounds, no forbidden hazard sample."""
        return ~(self.collision | self.altitude | self.forbidden)

    @property
    def geometric_feasible(self) -> BoolArray:
        """(P,) no collision and within altitude bounds (hazard ignored)."""
        return ~(self.collision | self.altitude)

    def breakdown(self, index: int, weights: CostWeights) -> dict[str, float]:
        """Weighted terms of one primitive (they sum to ``total``) and its clearance."""
        w = {t: getattr(weights, f"w_{t}") for t in TERMS}
        out = {t: float(_weighted(w[t], getattr(self, t)[index])) for t in TERMS}
        out["total"] = float(self.total[index])
        out["min_clearance_m"] = float(self.min_clearance_m[index])
        return out


def _weighted(w: float, value: FloatArray | float) -> FloatArray:
    """w·value, with a zero weight switching the term off entirely (no 0·inf = NaN)."""
    arr = np.asarray(value, dtype=float)
    return np.zeros_like(arr) if w == 0 else w * arr


def check_points_cost(values: object, shape: tuple[int, ...], name: str) -> FloatArray:
    """Validate what a user-supplied ObstacleDistance / HazardCost returned."""
    a = np.asarray(values, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name}: returned shape {a.shape}, expected {shape}")
    if np.any(np.isnan(a)):
        raise ValueError(f"{name}: returned NaN values")
    return a


@dataclass(frozen=True)
class Feasibility:
    """Why primitives are infeasible, all (P,): collision, altitude, forbidden
    (hazard ``inf``); the raw per-sample hazard (P, K) (None without a hazard term),
    the smallest obstacle distance (P,) [m] (exact below the collision limit, a
    lower bound at or above it: see :mod:`dfm2.planning.clearance`) and the squeeze
    (P,) [m] (zeros unless the hazard displaces the robot; module doc)."""

    collision: BoolArray
    altitude: BoolArray
    forbidden: BoolArray
    hazard: FloatArray | None
    min_clearance_m: FloatArray
    squeeze: FloatArray


def check_feasibility(
    points_m: FloatArray,
    start_m: FloatArray,
    weights: CostWeights,
    scene: PlanningScene,
    *,
    hazard_cost: FloatArray | None = None,
) -> Feasibility:
    """Hard constraints on future samples (P, K, 3) [m] of trajectories that start
    at the robot's position ``start_m`` (3,) among the scene's obstacles and hazard
    (see module doc). ``hazard_cost``: the scene's hazard term at the samples (P, K)
    when the caller has evaluated it already (checked by ``check_points_cost``)."""
    obstacles, hazard = scene.obstacles, scene.hazard
    P, K, _ = points_m.shape
    h = None
    if hazard is not None:
        h = hazard_cost
        if h is None:
            h = check_points_cost(hazard.cost(points_m), (P, K), "hazard")
        if np.any(h < 0):
            raise ValueError("hazard: returned negative costs (must be >= 0)")
    push = None
    if h is not None and weights.w_squeeze > 0 and getattr(hazard, "displaces_m", False):
        push = np.where(np.isinf(h), 0.0, h)
    if obstacles is None:
        clear, d0 = np.full((P, K), np.inf), np.inf
    else:
        limit = weights.clearance_m + (0.0 if push is None else push)  # scalar or (P, K)
        clear, d0 = sample_clearance(points_m, start_m, obstacles, limit, cap_at_start=push is None)
    min_clear = clear.min(axis=1)
    collision = min_clear < min(weights.clearance_m, d0)
    z, z0 = points_m[..., 2], start_m[2]
    low = (z < weights.min_altitude_m) & (z < z0)
    high = (z > weights.max_altitude_m) & (z > z0)
    altitude = np.any(low | high, axis=1)
    squeeze = np.zeros(P)
    if push is not None and np.isfinite(d0):
        # Exact clearance up to the limit; a sample already as close as the start
        # is judged from where it is (like the collision rule).
        room = np.minimum(clear, limit) - min(weights.clearance_m, d0)
        squeeze = np.maximum(push - room, 0.0).mean(axis=1)
    if h is None:
        return Feasibility(collision, altitude, np.zeros(P, bool), None, min_clear, squeeze)
    return Feasibility(collision, altitude, np.any(np.isinf(h), axis=1), h, min_clear, squeeze)


def _lookahead_line(
    rollout: Rollout,
    s_end_m: FloatArray,
    scene: PlanningScene,
    weights: CostWeights,
    max_speed_mps: float,
) -> FloatArray:
    """(P, LOOKAHEAD_SAMPLES, 3) [m] points on the segment that continues from each
    primitive's last sample parallel to the reference (module doc)."""
    reference, future = scene.reference, rollout.positions_m[:, 1:]
    step = reference.point_at(s_end_m + weights.hazard_lookahead_m)
    step = step - reference.point_at(s_end_m)  # (P, 3) along the path from each end
    # ... while keeping the primitive's climb rate (a climb over a jet goes on)
    dt = float(rollout.times_s[-1] - rollout.times_s[-2])
    vz = (future[:, -1, 2] - future[:, -2, 2]) / dt
    step[:, 2] += vz * weights.hazard_lookahead_m / max_speed_mps
    a = np.linspace(0.0, 1.0, LOOKAHEAD_SAMPLES + 1)[1:, None]  # (M, 1)
    line = future[:, -1, None] + a[None] * step[:, None]
    line[..., 2] = np.clip(line[..., 2], weights.min_altitude_m, weights.max_altitude_m)
    return line


def evaluate_rollout(
    rollout: Rollout,
    scene: PlanningScene,
    u_prev_mps: FloatArray,
    weights: CostWeights,
    max_speed_mps: float,
) -> CostTable:
    """Score all P primitives of ``rollout`` (started at rollout.positions_m[0, 0]) in
    ``scene`` (its reference, obstacles and hazard).

    u_prev_mps: (3,) setpoint being flown [m/s]; max_speed_mps: the library's largest
    speed (normalises progress and smoothness). The hazard term is evaluated once,
    on the samples and the look-ahead segment together.
    """
    reference, hazard = scene.reference, scene.hazard
    X = rollout.positions_m
    P = X.shape[0]
    start, future = X[0, 0], X[:, 1:]  # future: (P, T-1, 3)
    K = future.shape[1]
    horizon = float(rollout.times_s[-1])
    # Following the reference.
    s0 = float(reference.closest(start)[0])
    reach = float(np.sqrt(np.max(np.sum((future - start) ** 2, axis=2))))
    s_f, dist_f = reference.closest(future, (s0 - reach, s0 + reach))
    deviation = dist_f.mean(axis=1)
    progress = -(s_f[:, -1] - s0) / (max_speed_mps * horizon)
    smoothness = np.linalg.norm(rollout.commands_mps[:, 0] - u_prev_mps, axis=1) / max_speed_mps
    # The method-specific term, at the samples (and the look-ahead points after them).
    h_all = None
    if hazard is not None:
        points = future
        if weights.hazard_lookahead_m > 0:
            line = _lookahead_line(rollout, s_f[:, -1], scene, weights, max_speed_mps)
            points = np.concatenate([future, line], axis=1)
        h_all = check_points_cost(hazard.cost(points), points.shape[:2], "hazard")
    f = check_feasibility(
        future, start, weights, scene, hazard_cost=None if h_all is None else h_all[:, :K]
    )
    if h_all is None:
        haz = np.zeros(P)
    else:
        h = np.where(np.isinf(h_all), 0.0, h_all)
        haz = np.where(f.forbidden, np.inf, h.mean(axis=1))
    total = (
        _weighted(weights.w_deviation, deviation)
        + _weighted(weights.w_progress, progress)
        + _weighted(weights.w_smoothness, smoothness)
        + _weighted(weights.w_hazard, haz)
        + _weighted(weights.w_squeeze, f.squeeze)
    )
    return CostTable(
        f.collision,
        f.altitude,
        f.forbidden,
        f.min_clearance_m,
        deviation,
        progress,
        smoothness,
        haz,
        f.squeeze,
        total,
    )
