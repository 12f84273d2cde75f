"""DROAN-GL: the trajectory-library planner every method shares (paper §VI-B).

Each planning cycle rolls out the whole primitive library from the robot's state
(base heading = the reference path's direction at the robot's closest point),
scores all primitives in one batch (:mod:`dfm2.planning.library_costs`) and picks
the cheapest feasible one. Methods differ only in the ``hazard`` term passed in.

Choice and fallbacks (``last_status``)
    ``"ok"``: some regular primitive (not stop / rewind) is feasible → the
    min-cost feasible primitive (stop and rewind compete on cost too, so a hazard
    ahead can make the robot stop or back off). Otherwise ``"stop"`` if the stop
    primitive is geometrically feasible (hazard ignored, so a robot inside a hard
    keep-out can still halt), else ``"rewind"`` likewise, else ``"blocked"`` (None).

Commitment (:meth:`TrajectoryLibraryPlanner.step`)
    The robot flies its committed plan. Every 1/``replan_hz`` s the planner
    re-checks it; it switches to a fresh plan only when the committed one has
    been flown for ``commit_s`` (or has less than ``commit_s`` left), when its
    remaining samples became infeasible (a new obstacle, or a hazard cost of
    ``keep_out_cost`` or more: a new keep-out sphere), when the robot is more than
    ``max_tracking_error_m`` off it, or when it is a hold plan.
    So between switches x_plan(t) is a fixed reference and the disturbance signal
    ν = ‖x_obs − x_plan(t)‖ measures how far the world pushed the robot off it.

Command history
    :meth:`TrajectoryLibraryPlanner.step` records every command it returns in
    ``history`` (:class:`~dfm2.planning.response.CommandHistory`); rollouts start
    from what those commands still do to the robot (the step-response model of
    :mod:`dfm2.planning.primitives`). Call ``reset()`` at an episode's start.

Command (:meth:`TrajectoryLibraryPlanner.command`)
    u = u_plan(t) + k_p (x_plan(t) − x_obs), yaw rate = ω_plan + k_ψ·wrap(ψ(u_plan)
    − ψ) (turn to face the direction of travel). u_plan is the plan's *setpoint*;
    feeding its modelled velocity instead would add the velocity loop's lag twice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dfm2._checks import as_float_array, check_positive
from dfm2.planning.base import KEEP_OUT_COST, Plan, Planner, PlanningScene
from dfm2.planning.library_costs import CostTable, CostWeights, check_feasibility, evaluate_rollout
from dfm2.planning.primitives import PrimitiveLibrary, PrimitiveLibraryConfig, Rollout
from dfm2.types import RobotState, VelocityCommand

__all__ = ["TrajectoryLibraryConfig", "TrajectoryLibraryPlanner"]


@dataclass(frozen=True)
class TrajectoryLibraryConfig:
    """Settings of :class:`TrajectoryLibraryPlanner` (same for every method).

    robot_radius_m, safety_margin_m: collision envelope and extra clearance [m].
    w_deviation, w_progress, w_smoothness, w_hazard, w_squeeze: cost weights (≥ 0;
        squeeze: see :mod:`dfm2.planning.library_costs`).
    hazard_lookahead_m: the hazard term also counts the exposure on a segment this
        long [m] continuing from a primitive's end parallel to the reference (0: off).
    replan_hz: how often the committed plan is re-checked [Hz].
    commit_s: minimum time a plan is flown unless it becomes infeasible [s].
    min_altitude_m, max_altitude_m: allowed altitude band [m].
    position_gain_per_s: k_p of the position feedback toward x_plan(t) [1/s].
    yaw_gain_per_s: k_ψ turning the nose toward the direction of travel [1/s].
    max_command_speed_mps: commands are clipped to this speed [m/s].
    max_tracking_error_m: beyond this distance from x_plan(t) the plan is dropped [m].
    keep_out_cost: a committed plan whose remaining samples reach this per-sample
        hazard cost (inside a keep-out sphere) is dropped (``inf`` always is).
    """

    robot_radius_m: float = 0.25
    safety_margin_m: float = 0.15
    w_deviation: float = 1.0
    w_progress: float = 2.0
    w_smoothness: float = 0.2
    w_hazard: float = 1.0
    w_squeeze: float = 10.0
    hazard_lookahead_m: float = 4.0
    replan_hz: float = 5.0
    commit_s: float = 1.0
    min_altitude_m: float = 0.5
    max_altitude_m: float = 4.5
    position_gain_per_s: float = 1.0
    yaw_gain_per_s: float = 1.0
    max_command_speed_mps: float = 2.0
    max_tracking_error_m: float = 1.0
    keep_out_cost: float = KEEP_OUT_COST

    def __post_init__(self) -> None:
        check_positive(self.robot_radius_m, "robot_radius_m")
        non_negative = (
            "safety_margin_m",
            "w_deviation",
            "w_progress",
            "w_smoothness",
            "w_hazard",
            "w_squeeze",
            "hazard_lookahead_m",
            "commit_s",
            "position_gain_per_s",
            "yaw_gain_per_s",
        )
        for name in non_negative:
            check_positive(getattr(self, name), name, allow_zero=True)
        for name in ("replan_hz", "max_command_speed_mps", "max_tracking_error_m"):
            check_positive(getattr(self, name), name)
        if not float(self.keep_out_cost) > 0:
            raise ValueError(
                f"keep_out_cost: must be > 0 (inf allowed), got {self.keep_out_cost!r}"
            )
        lo, hi = float(self.min_altitude_m), float(self.max_altitude_m)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"min_altitude_m: must be < max_altitude_m, got {lo} and {hi}")

    def weights(self) -> CostWeights:
        """The subset the cost evaluation needs."""
        return CostWeights(
            self.robot_radius_m + self.safety_margin_m,
            self.min_altitude_m,
            self.max_altitude_m,
            self.w_deviation,
            self.w_progress,
            self.w_smoothness,
            self.w_hazard,
            self.w_squeeze,
            self.hazard_lookahead_m,
        )


def _check_inputs(
    state: RobotState, t_s: float, scene: object
) -> tuple[np.ndarray, np.ndarray, float]:
    p = as_float_array(getattr(state, "position_m", None), "state.position_m", ndim=1, last_dim=3)
    v = as_float_array(
        getattr(state, "velocity_mps", None), "state.velocity_mps", ndim=1, last_dim=3
    )
    t = float(t_s)
    if not math.isfinite(t):
        raise ValueError(f"t_s: must be finite, got {t_s!r}")
    if not isinstance(scene, PlanningScene):
        raise ValueError(f"scene: expected a PlanningScene, got {type(scene).__name__}")
    return p, v, t


class TrajectoryLibraryPlanner(Planner):
    """Trajectory-library planner over a :class:`PrimitiveLibrary` (see module doc).

    After :meth:`plan`: ``last_status``, ``last_rollout`` (:class:`Rollout`) and
    ``last_costs`` (:class:`CostTable`) describe the cycle. ``committed`` is the
    plan :meth:`step` is flying.
    """

    def __init__(
        self,
        primitives_config: PrimitiveLibraryConfig | None = None,
        config: TrajectoryLibraryConfig | None = None,
    ) -> None:
        self.library = PrimitiveLibrary(primitives_config)
        self.config = TrajectoryLibraryConfig() if config is None else config
        if self.config.commit_s > self.library.config.horizon_s:
            raise ValueError(
                f"commit_s: {self.config.commit_s} s exceeds the primitive horizon "
                f"{self.library.config.horizon_s} s"
            )
        self._weights = self.config.weights()
        self.last_status = "ok"
        self.last_rollout: Rollout | None = None
        self.last_costs: CostTable | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the committed plan and the commands sent (e.g. at the start of an
        episode)."""
        self.committed: Plan | None = None
        self._last_check_t: float | None = None
        self.history = self.library.new_history()

    # ------------------------------------------------------------------ planning
    def evaluate(
        self, state: RobotState, t_s: float, scene: PlanningScene
    ) -> tuple[Rollout, CostTable]:
        """Roll out and score every primitive from ``state`` in ``scene`` (no choice
        made); the smoothness term compares with the committed plan's setpoint at ``t_s``."""
        p, v, t = _check_inputs(state, t_s, scene)
        s0, _ = scene.reference.closest(p)
        tangent = scene.reference.tangent_at(s0)
        heading = math.atan2(tangent[1], tangent[0])
        rollout = self.library.rollout(p, v, heading, self.history, t)
        prev = self.committed
        u_prev = v if prev is None or prev.status == "hold" else prev.command_at(t)
        max_speed = self.library.config.max_speed_mps
        costs = evaluate_rollout(rollout, scene, u_prev, self._weights, max_speed)
        return rollout, costs

    def plan(self, state: RobotState, t_s: float, scene: PlanningScene) -> Plan | None:
        """The best plan from ``state`` in ``scene`` now (see module doc); None when
        blocked. Does not commit it — :meth:`step` does."""
        rollout, costs = self.evaluate(state, t_s, scene)
        self.last_rollout, self.last_costs = rollout, costs
        lib = self.library
        feasible = costs.feasible
        if np.any(feasible & lib.is_moving):
            index, status = int(np.argmin(np.where(feasible, costs.total, np.inf))), "ok"
        elif costs.geometric_feasible[lib.stop_index]:
            index, status = lib.stop_index, "stop"
        elif costs.geometric_feasible[lib.rewind_index]:
            index, status = lib.rewind_index, "rewind"
        else:
            self.last_status = "blocked"
            return None
        self.last_status = status
        return Plan(
            start_time_s=float(t_s),
            times_s=rollout.times_s,
            positions_m=rollout.positions_m[index],
            velocities_mps=rollout.velocities_mps[index],
            commands_mps=rollout.commands_mps[index],
            yaw_rate_radps=float(lib.yaw_rates_radps[index]),
            primitive_index=index,
            primitive_name=lib.names[index],
            costs=costs.breakdown(index, self._weights),
            status=status,
        )

    # ---------------------------------------------------------------- commitment
    def needs_replan(self, t_s: float) -> bool:
        """Whether the committed plan is due for a check at ``t_s`` [s]: no plan,
        1/replan_hz since the last check, or less than ``commit_s`` left."""
        if self.committed is None or self._last_check_t is None:
            return True
        if t_s - self._last_check_t >= 1.0 / self.config.replan_hz - 1e-9:
            return True
        return self.committed.remaining_s(t_s) < self.config.commit_s

    def _must_switch(self, t: float, p: np.ndarray, scene: PlanningScene) -> bool:
        c, cfg = self.committed, self.config
        if c is None or c.status == "hold":
            return True
        if t - c.start_time_s >= cfg.commit_s - 1e-9 or c.remaining_s(t) < cfg.commit_s:
            return True
        if np.linalg.norm(p - c.position_at(t)) > cfg.max_tracking_error_m:
            return True
        f = check_feasibility(c.samples_from(t)[None], p, self._weights, scene)
        keep_out = f.hazard is not None and bool(np.any(f.hazard >= cfg.keep_out_cost))
        return bool(f.collision[0] or f.altitude[0] or f.forbidden[0] or keep_out)

    def step(self, state: RobotState, t_s: float, scene: PlanningScene) -> VelocityCommand:
        """One control tick in ``scene``: re-check / replan per the commitment rule, then
        the command that flies the committed plan. When blocked the robot holds position."""
        p, _, t = _check_inputs(state, t_s, scene)
        if self._last_check_t is not None and t < self._last_check_t:
            raise ValueError(f"t_s: went backwards ({t} < {self._last_check_t}); call reset()")
        if self.needs_replan(t):
            self._last_check_t = t
            if self._must_switch(t, p, scene):
                new = self.plan(state, t, scene)
                c = self.library.config
                self.committed = new if new is not None else Plan.hold(p, t, c.horizon_s, c.dt_s)
        cmd = self.command(self.committed, t, state)
        self.history.record(t, cmd.as_array()[:3], state.velocity_mps)
        return cmd

    def command(self, plan: Plan | None, t_s: float, state: RobotState) -> VelocityCommand:
        """Velocity command flying ``plan`` at ``t_s`` from ``state`` (hover if None)."""
        if plan is None:
            return VelocityCommand()
        cfg = self.config
        p = as_float_array(state.position_m, "state.position_m", ndim=1, last_dim=3)
        u = plan.command_at(t_s)
        v = u + cfg.position_gain_per_s * (plan.position_at(t_s) - p)
        yaw_rate = plan.yaw_rate_radps
        if cfg.yaw_gain_per_s > 0 and math.hypot(u[0], u[1]) > 0.1:
            err = math.atan2(u[1], u[0]) - state.yaw_rad
            yaw_rate += cfg.yaw_gain_per_s * math.atan2(math.sin(err), math.cos(err))
        return VelocityCommand(float(v[0]), float(v[1]), float(v[2]), float(yaw_rate)).validated(
            cfg.max_command_speed_mps
        )
