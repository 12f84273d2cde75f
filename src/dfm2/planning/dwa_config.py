"""Settings of the Dynamic Window Approach planner and the plan it returns
(:mod:`dfm2.planning.dwa` has the planner; both import from there).

Frames and units as in :mod:`dfm2.planning.dwa`: world frame ENU, positions [m], yaw
[rad], forward speed v [m/s], yaw rate w [rad/s], times [s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import check_positive
from dfm2.planning.base import Plan

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

TERMS = ("heading", "goal", "clearance", "speed", "path", "hazard")
_WEIGHTS = tuple(f"w_{t}" for t in TERMS)
_POSITIVE = (
    *("max_speed_mps", "max_yaw_rate_rps", "max_accel_mps2", "max_yaw_accel_rps2", "dt_s"),
    *("horizon_s", "rollout_dt_s", "robot_radius_m", "clearance_scale_m", "goal_tolerance_m"),
    *("lookahead_m", "path_scale_m"),
)


@dataclass(frozen=True)
class DWAConfig:
    """Settings of :class:`DWAPlanner` (defaults: a 0.4 m wide indoor robot).

    max_speed_mps, min_speed_mps: forward speed limits [m/s]; min ≤ 0 (< 0 allows
        reversing), max > 0.
    max_yaw_rate_rps: |w| limit [rad/s].
    max_accel_mps2, max_yaw_accel_rps2: |dv/dt| [m/s²] and |dw/dt| [rad/s²] limits.
    dt_s: control period [s]: the dynamic window is what these reach in dt_s.
    horizon_s, rollout_dt_s: rollout length and sample spacing [s] (keep
        max_speed·rollout_dt well below robot_radius so no wall slips between samples).
    v_samples, w_samples: grid size of the dynamic window (≥ 2 each).
    robot_radius_m, safety_margin_m: collision envelope and extra clearance [m].
    clearance_scale_m: clearance above the limit beyond which the clearance
        term is 0 [m].
    goal_tolerance_m: distance to the goal at which the robot stops [m].
    lookahead_m: with a reference, the heading/goal target is the reference point
        this far [m] (arc length) ahead of the robot's projection.
    path_scale_m: distance to the reference counted as a path cost of 1 [m].
    w_heading, w_goal, w_clearance, w_speed, w_path, w_hazard: cost weights (≥ 0).
    hazard_height_m: height [m] at which rollouts are lifted to 3-D for the hazard
        cost (the sensor height that felt the disturbance).
    hazard_to_target: count the hazard on the straight line from each rollout's
        end to the target too (module docstring); False: mean over the rollout.
    """

    max_speed_mps: float = 0.6
    min_speed_mps: float = 0.0
    max_yaw_rate_rps: float = 1.5
    max_accel_mps2: float = 1.0
    max_yaw_accel_rps2: float = 3.0
    dt_s: float = 0.1
    horizon_s: float = 2.0
    rollout_dt_s: float = 0.1
    v_samples: int = 7
    w_samples: int = 15
    robot_radius_m: float = 0.2
    safety_margin_m: float = 0.05
    clearance_scale_m: float = 0.5
    goal_tolerance_m: float = 0.15
    lookahead_m: float = 1.5
    path_scale_m: float = 0.5
    w_heading: float = 0.05
    w_goal: float = 1.0
    w_clearance: float = 0.3
    w_speed: float = 0.2
    w_path: float = 0.3
    w_hazard: float = 4.0
    hazard_height_m: float = 0.5
    hazard_to_target: bool = True

    def __post_init__(self) -> None:
        for name in _POSITIVE:
            check_positive(getattr(self, name), name)
        for name in ("safety_margin_m", *_WEIGHTS):
            check_positive(getattr(self, name), name, allow_zero=True)
        vmin = float(self.min_speed_mps)
        if not (math.isfinite(vmin) and -self.max_speed_mps <= vmin <= 0.0):
            raise ValueError(
                f"min_speed_mps: must be in [-max_speed_mps, 0], got {self.min_speed_mps!r}"
            )
        if self.horizon_s < self.rollout_dt_s:
            raise ValueError(
                f"horizon_s: must be >= rollout_dt_s ({self.rollout_dt_s}), got {self.horizon_s!r}"
            )
        for name in ("v_samples", "w_samples"):
            n = getattr(self, name)
            if not isinstance(n, int | np.integer) or isinstance(n, bool) or n < 2:
                raise ValueError(f"{name}: must be an integer >= 2, got {n!r}")
        if not math.isfinite(float(self.hazard_height_m)):
            raise ValueError(f"hazard_height_m: must be finite, got {self.hazard_height_m!r}")

    @property
    def times_s(self) -> FloatArray:
        """(T,) rollout sample times [s], 0 … horizon_s."""
        n = max(round(self.horizon_s / self.rollout_dt_s), 1)
        return np.arange(n + 1) * self.rollout_dt_s


@dataclass(frozen=True, eq=False)
class DWAPlan:
    """Result of one :meth:`DWAPlanner.plan` call.

    command_vw: (2,) chosen (v_mps, w_rps), to be applied for one control period.
    rollout: (T, 3) predicted [x_m, y_m, yaw_rad] under that command (world; yaw
        unwrapped, like every rollout's).
    times_s: (T,) sample times of the rollouts [s], starting at 0.
    status: ``"ok"``, ``"reached"`` (within goal tolerance: stopping) or
        ``"blocked"`` (no feasible rollout: stop / rotate in place).
    index: row of the chosen candidate; -1 for the reached / blocked command.
    target_xy: (2,) point the heading and goal terms aimed at [m] (the goal, or
        the reference point ``lookahead_m`` ahead).
    candidates_vw: (S, 2) sampled (v, w) of the dynamic window.
    rollouts: (S, T, 3) their rollouts.
    feasible: (S,) bool; clearance_m: (S,) minimum obstacle distance over samples
        k ≥ 1 [m] (``inf`` without obstacles).
    terms: term name → (S,) unweighted cost (see :data:`TERMS`).
    total_cost: (S,) weighted sum, ``inf`` where infeasible.
    """

    command_vw: FloatArray
    rollout: FloatArray
    times_s: FloatArray
    status: str
    index: int
    target_xy: FloatArray
    candidates_vw: FloatArray
    rollouts: FloatArray
    feasible: BoolArray
    clearance_m: FloatArray
    terms: dict[str, FloatArray]
    total_cost: FloatArray

    @property
    def blocked(self) -> bool:
        """True when no candidate was feasible."""
        return self.status == "blocked"

    @property
    def costs(self) -> dict[str, float]:
        """Cost breakdown of the chosen candidate (empty for a fallback command)."""
        if self.index < 0:
            return {}
        out = {k: float(v[self.index]) for k, v in self.terms.items()}
        out["total"] = float(self.total_cost[self.index])
        return out

    def to_plan(self, start_time_s: float, height_m: float = 0.0) -> Plan:
        """The chosen rollout as a 3-D :class:`~dfm2.planning.base.Plan` (τ_ref) at
        ``height_m`` [m], starting at absolute time ``start_time_s`` [s]."""
        if not math.isfinite(height_m):
            raise ValueError(f"height_m: must be finite, got {height_m!r}")
        v, w = (float(c) for c in self.command_vw)
        yaw = self.rollout[:, 2]
        pos = np.column_stack([self.rollout[:, :2], np.full(len(yaw), float(height_m))])
        vel = np.column_stack([v * np.cos(yaw), v * np.sin(yaw), np.zeros(len(yaw))])
        return Plan(
            float(start_time_s),
            self.times_s.copy(),
            pos,
            vel,
            vel.copy(),
            yaw_rate_radps=w,
            primitive_index=self.index,
            primitive_name=f"dwa_v{v:+.2f}_w{w:+.2f}",
            costs=self.costs,
            status="ok" if self.status == "ok" else "stop",
        )
