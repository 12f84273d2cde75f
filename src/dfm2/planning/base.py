"""Interfaces of the planning package: what a planner needs and what it returns.

Frames and units: every position is world ENU [m], every velocity world frame
[m/s], times [s]. A *primitive rollout* is an array of shape (P, T, 3): P candidate
motions, T time samples each.

* :class:`ObstacleDistance` — anything that answers "how far is the nearest
  obstacle" for a batch of points (:class:`dfm2.mapping.OccupancyMap` does).
* :class:`HazardCost` — the method-specific hazard term (DESIGN.md, "Methods
  compared"): a non-negative cost per rollout sample. ``inf`` marks a sample as
  forbidden (a hard keep-out).
* :class:`Plan` — the trajectory the robot commits to (τ_ref in the paper); the
  disturbance signal ν = ‖x_obs − x_plan(t)‖ is measured against it.
* :class:`PlanningScene` — what a planner plans in: the reference path, the
  obstacles and the hazard cost (checked once, passed as one).
* :class:`Planner` — the planning interface shared by the trajectory library and,
  later, DWA.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2._checks import as_float_array
from dfm2.planning.reference import ReferencePath

if TYPE_CHECKING:
    from dfm2.types import RobotState

FloatArray = NDArray[np.float64]

__all__ = ["KEEP_OUT_COST", "HazardCost", "ObstacleDistance", "Plan", "Planner", "PlanningScene"]

# Per-sample hazard cost that means "inside a keep-out region": the default cost of
# a sample inside a SphereKeepOutCost sphere, and the level at which the planner
# drops a committed plan that now runs into one. Geometric cost terms are O(1).
KEEP_OUT_COST = 100.0


@runtime_checkable
class ObstacleDistance(Protocol):
    """Distance to the nearest obstacle; :class:`dfm2.mapping.OccupancyMap` satisfies it.

    An implementation may also offer ``distance_to_nearest_below(points, bound_m)``:
    the same distances where they are below ``bound_m`` (> 0) [m], any value ≥ it
    (e.g. ``inf``) elsewhere. The trajectory-library planner then bounds its
    clearance queries by what each sample needs (:mod:`dfm2.planning.clearance`).
    """

    def distance_to_nearest(self, points: ArrayLike) -> FloatArray:
        """(N,) Euclidean distance [m] from (N, 3) world points [m] to the nearest
        obstacle (``inf`` when there is none; 0 or less inside one)."""
        ...


@runtime_checkable
class HazardCost(Protocol):
    """A per-sample hazard cost over primitive rollouts (the term methods differ in)."""

    def cost(self, points: ArrayLike) -> FloatArray:
        """(P, T) non-negative cost of (P, T, 3) world points [m]; ``inf`` = forbidden."""
        ...


@dataclass(frozen=True)
class Plan:
    """A committed trajectory: the chosen primitive's rollout from the robot's state.

    Attributes
    ----------
    start_time_s: absolute time [s] at which the plan starts (its first sample).
    times_s: (T,) sample times [s] *relative to* ``start_time_s``; times_s[0] = 0,
        increasing, evenly spaced.
    positions_m: (T, 3) modelled positions [m, world ENU]; positions_m[0] is the
        robot's position when the plan was made.
    velocities_mps: (T, 3) modelled velocities [m/s, world] (the first-order
        response to ``commands_mps``).
    commands_mps: (T, 3) velocity setpoints [m/s, world], held constant from each
        sample to the next (zero-order hold); the last one continues the plan.
    yaw_rate_radps: heading turn rate of the primitive [rad/s] (about +z).
    primitive_index: row of the primitive in its library; -1 for a hold plan.
    primitive_name: readable name (``"stop"``, ``"rewind"``, ``"v1.0_w+0.3_c+0.0_h+0.00"``…).
    costs: cost breakdown of the chosen primitive (term name → value, and ``total``).
    status: how it was chosen: ``"ok"``, ``"stop"``, ``"rewind"`` or ``"hold"``.
    """

    start_time_s: float
    times_s: FloatArray
    positions_m: FloatArray
    velocities_mps: FloatArray
    commands_mps: FloatArray
    yaw_rate_radps: float = 0.0
    primitive_index: int = -1
    primitive_name: str = "hold"
    costs: dict[str, float] = field(default_factory=dict)
    status: str = "ok"

    def __post_init__(self) -> None:
        if not np.isfinite(self.start_time_s):
            raise ValueError(f"start_time_s: must be finite, got {self.start_time_s!r}")
        t = as_float_array(self.times_s, "times_s", ndim=1, min_rows=2)
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise ValueError("times_s: must start at 0 and increase strictly")
        for name in ("positions_m", "velocities_mps", "commands_mps"):
            a = as_float_array(getattr(self, name), name, ndim=2, last_dim=3)
            if len(a) != len(t):
                raise ValueError(f"{name}: has {len(a)} rows but times_s has {len(t)}")

    @classmethod
    def hold(cls, position_m: ArrayLike, t_s: float, horizon_s: float, dt_s: float) -> Plan:
        """A plan that hovers at ``position_m`` (3,) [m] from ``t_s`` for ``horizon_s``."""
        p = as_float_array(position_m, "position_m", ndim=1, last_dim=3)
        n = max(round(horizon_s / dt_s), 1) + 1
        times = np.arange(n) * dt_s
        zeros = np.zeros((n, 3))
        return cls(float(t_s), times, np.tile(p, (n, 1)), zeros, zeros.copy(), status="hold")

    @property
    def dt_s(self) -> float:
        """Sample spacing [s]."""
        return float(self.times_s[1] - self.times_s[0])

    @property
    def end_time_s(self) -> float:
        """Absolute time [s] of the last sample."""
        return self.start_time_s + float(self.times_s[-1])

    def remaining_s(self, t_s: float) -> float:
        """Time [s] left in the plan at absolute time ``t_s`` (≥ 0)."""
        return max(self.end_time_s - float(t_s), 0.0)

    def position_at(self, t_s: ArrayLike) -> FloatArray:
        """x_plan(t): (3,) for a scalar absolute time [s], (N, 3) for (N,) times;
        linear between samples, held at the first / last sample outside the plan."""
        t = np.asarray(t_s, dtype=float) - self.start_time_s
        out = np.stack([np.interp(t, self.times_s, self.positions_m[:, k]) for k in range(3)])
        return np.moveaxis(out, 0, -1)

    def command_at(self, t_s: ArrayLike) -> FloatArray:
        """Velocity setpoint [m/s, world] at absolute time(s) ``t_s``: (3,) or (N, 3),
        zero-order hold; before the plan the first, after it the last setpoint."""
        t = np.asarray(t_s, dtype=float) - self.start_time_s
        k = np.clip(np.floor(t / self.dt_s + 1e-9).astype(int), 0, len(self.times_s) - 1)
        return self.commands_mps[k]

    def samples_from(self, t_s: float) -> FloatArray:
        """(K, 3) positions [m] of the samples at or after absolute time ``t_s``
        (at least the last one): the part of the plan still to be flown."""
        k = int(np.searchsorted(self.times_s, float(t_s) - self.start_time_s - 1e-9))
        return self.positions_m[min(k, len(self.times_s) - 1) :]


@dataclass(frozen=True)
class PlanningScene:
    """What a planner plans in: the ``reference`` path to follow, the ``obstacles`` to
    keep clear of (None: none) and the ``hazard`` cost to weigh (None: geometry only).
    Checked on construction."""

    reference: ReferencePath
    obstacles: ObstacleDistance | None = None
    hazard: HazardCost | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.reference, ReferencePath):
            got = type(self.reference).__name__
            raise ValueError(f"reference: expected a ReferencePath, got {got}")
        if self.obstacles is not None and not isinstance(self.obstacles, ObstacleDistance):
            raise ValueError("obstacles: needs a distance_to_nearest(points) method (or None)")
        if self.hazard is not None and not isinstance(self.hazard, HazardCost):
            raise ValueError("hazard: needs a cost(points) method (or None)")


class Planner(ABC):
    """A local planner choosing a trajectory that follows a global reference path.

    ``last_status`` tells what the last :meth:`plan` call did: ``"ok"`` (a regular
    choice), ``"stop"`` / ``"rewind"`` (fallbacks when nothing else was feasible) or
    ``"blocked"`` (nothing feasible: ``plan`` returned None).
    """

    last_status: str = "ok"

    @abstractmethod
    def plan(self, state: RobotState, t_s: float, scene: PlanningScene) -> Plan | None:
        """Best plan from ``state`` at absolute time ``t_s`` [s] along the scene's
        reference, avoiding its obstacles and weighing its hazard; None when nothing is
        feasible."""
