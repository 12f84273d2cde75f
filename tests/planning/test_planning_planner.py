"""Trajectory-library planner: choice, feasibility, fallbacks, vectorised cost, inputs."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.planning import (
    BoxObstacles,
    GaussianHazardCost,
    PlanningScene,
    PrimitiveLibraryConfig,
    ReferencePath,
    SphereKeepOutCost,
    TrajectoryLibraryConfig,
    TrajectoryLibraryPlanner,
)
from dfm2.planning.library_costs import LOOKAHEAD_SAMPLES
from dfm2.types import RobotState

Z = 1.5
REF = ReferencePath([[0.0, 0.0, Z], [20.0, 0.0, Z]])
OPEN = PlanningScene(REF)  # the reference alone: no obstacles, no hazard


def state(x: list[float], v: list[float] | None = None, yaw: float = 0.0) -> RobotState:
    v = [0.0, 0.0, 0.0] if v is None else v
    return RobotState(np.array(x, float), np.array(v, float), np.array([0, 0, yaw]), np.zeros(3))


def cell(center: list[float], half: list[float], t: float = 0.2) -> BoxObstacles:
    """Six slabs of thickness ``t`` enclosing the box center ± half (free inside)."""
    c, h = np.asarray(center, float), np.asarray(half, float)
    lo, hi = [], []
    for axis in range(3):
        for sign in (-1, 1):
            a, b = c - h - t, c + h + t
            if sign < 0:
                b = b.copy()
                b[axis] = c[axis] - h[axis]
            else:
                a = a.copy()
                a[axis] = c[axis] + h[axis]
            lo.append(a)
            hi.append(b)
    return BoxObstacles(np.array(lo), np.array(hi))


def test_empty_world_goes_along_the_reference_at_cruise_speed() -> None:
    planner = TrajectoryLibraryPlanner()
    plan = planner.plan(state([2.0, 0.0, Z], [1.5, 0, 0]), 3.0, OPEN)
    assert plan is not None and planner.last_status == "ok" and plan.status == "ok"
    assert plan.primitive_name == "v1.5_w+0.0_c+0.0_h+0.00"
    assert plan.start_time_s == 3.0
    np.testing.assert_allclose(plan.positions_m[-1], [2.0 + 1.5 * 2.0, 0.0, Z], atol=1e-9)
    terms = ("deviation", "progress", "smoothness", "hazard")
    assert plan.costs["total"] == pytest.approx(sum(plan.costs[k] for k in terms))
    assert plan.costs["deviation"] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(plan.position_at(4.0), [3.5, 0.0, Z], atol=1e-9)


def test_never_picks_a_colliding_primitive_near_a_wall() -> None:
    wall = BoxObstacles([[4.0, -3.0, 0.0]], [[4.4, 3.0, 5.0]])
    planner = TrajectoryLibraryPlanner()
    limit = planner.config.robot_radius_m + planner.config.safety_margin_m
    rng = np.random.default_rng(0)
    for _ in range(40):
        x = [rng.uniform(1.0, 3.5), rng.uniform(-1, 1), Z]
        v = [rng.uniform(0, 1.5), rng.uniform(-0.5, 0.5), 0.0]
        plan = planner.plan(state(x, v), 0.0, PlanningScene(REF, wall))
        if plan is None:
            continue
        d = wall.distance_to_nearest(plan.positions_m[1:])
        d0 = wall.distance_to_nearest(np.array([x]))[0]
        assert d.min() >= min(limit, d0) - 1e-12
        costs = planner.last_costs
        assert costs is not None
        # every primitive that crosses the margin is flagged
        X = planner.last_rollout.positions_m[:, 1:]
        crossing = (
            wall.distance_to_nearest(X.reshape(-1, 3)).reshape(X.shape[:2]) < min(limit, d0)
        ).any(1)
        np.testing.assert_array_equal(costs.collision, crossing)


def test_boxed_in_at_rest_stops() -> None:
    box = cell([0.0, 0.0, Z], [0.7, 0.7, 0.7])
    planner = TrajectoryLibraryPlanner()
    plan = planner.plan(state([0.0, 0.0, Z]), 0.0, PlanningScene(REF, box))
    assert planner.last_status == "stop" and plan is not None and plan.primitive_name == "stop"
    assert not planner.last_costs.feasible[planner.library.is_moving].any()


def test_moving_into_a_dead_end_rewinds_and_blocked_returns_none() -> None:
    # corridor |y| < 0.75 closed 0.9 m ahead: stopping coasts τ·v = 0.75 m, too far
    # (a first-order loop with τ = 0.5 s, so that the geometry reads off the doc)
    corridor = BoxObstacles(
        [[-5, 0.75, 0], [-5, -3, 0], [0.9, -3, 0]], [[5, 3, 5], [5, -0.75, 5], [3, 3, 5]]
    )
    planner = TrajectoryLibraryPlanner(PrimitiveLibraryConfig(horizontal_step_response=None))
    plan = planner.plan(state([0.0, 0.0, Z], [1.5, 0, 0]), 0.0, PlanningScene(REF, corridor))
    assert planner.last_status == "rewind" and plan is not None
    assert plan.primitive_name == "rewind" and plan.positions_m[-1, 0] < 0.0
    assert corridor.distance_to_nearest(plan.positions_m).min() >= 0.4
    # also closed behind: nothing is feasible
    closed = BoxObstacles(
        np.r_[corridor.lo_m, [[-3.0, -3, 0]]], np.r_[corridor.hi_m, [[-0.3, 3, 5]]]
    )
    assert planner.plan(state([0.0, 0.0, Z], [1.5, 0, 0]), 0.0, PlanningScene(REF, closed)) is None
    assert planner.last_status == "blocked"


def test_altitude_band_is_a_hard_constraint_except_getting_back() -> None:
    planner = TrajectoryLibraryPlanner()
    ref_low = ReferencePath([[0, 0, 0.2], [20, 0, 0.2]])  # a reference below the floor band
    plan = planner.plan(state([0.0, 0.0, 0.6]), 0.0, PlanningScene(ref_low))
    assert plan is not None and plan.positions_m[:, 2].min() >= 0.5
    # already below the band: climbing back is allowed, sinking further is not
    planner.plan(state([0.0, 0.0, 0.3]), 0.0, OPEN)
    lib, costs = planner.library, planner.last_costs
    assert costs.altitude[lib.climb_rates_mps < 0].all()
    assert not costs.altitude[lib.climb_rates_mps > 0].any()


def test_inside_a_hard_keep_out_falls_back_to_stop() -> None:
    sphere = SphereKeepOutCost([[0.0, 0.0, Z]], 3.0, inside_cost=np.inf)
    planner = TrajectoryLibraryPlanner()
    plan = planner.plan(state([0.0, 0.0, Z]), 0.0, PlanningScene(REF, None, sphere))
    assert planner.last_status == "stop" and plan is not None and plan.primitive_name == "stop"
    assert planner.last_costs.forbidden.all()


def test_cost_is_vectorised_same_as_a_per_primitive_loop() -> None:
    wall = BoxObstacles([[3.0, -3.0, 0.0], [0.0, 1.2, 0.0]], [[3.4, 0.5, 5.0], [6.0, 2.0, 5.0]])
    hazard = GaussianHazardCost([[2.0, -0.8, Z], [1.0, 0.5, 2.0]], 0.7, [2.0, 1.0])
    cfg = TrajectoryLibraryConfig()
    planner = TrajectoryLibraryPlanner(config=cfg)
    st = state([0.5, 0.2, Z], [1.0, 0.3, 0.1])
    rollout, costs = planner.evaluate(st, 0.0, PlanningScene(REF, wall, hazard))
    lib = planner.library
    limit = cfg.robot_radius_m + cfg.safety_margin_m
    d0 = wall.distance_to_nearest(st.position_m[None])[0]
    s0 = REF.closest(st.position_m)[0]
    vmax, horizon = lib.config.max_speed_mps, lib.config.horizon_s
    for p in range(lib.n_primitives):  # the slow reference
        X = rollout.positions_m[p, 1:]
        d = wall.distance_to_nearest(X)
        assert costs.collision[p] == bool(np.any(d < min(limit, d0)))
        if d.min() < limit:
            assert costs.min_clearance_m[p] == pytest.approx(d.min())
        else:
            assert costs.min_clearance_m[p] <= d.min() + 1e-12
        s, dist = REF.closest(X)
        assert costs.deviation[p] == pytest.approx(dist.mean())
        assert costs.progress[p] == pytest.approx(-(s[-1] - s0) / (vmax * horizon))
        du = rollout.commands_mps[p, 0] - st.velocity_mps
        assert costs.smoothness[p] == pytest.approx(np.linalg.norm(du) / vmax)
        step = REF.point_at(s[-1] + cfg.hazard_lookahead_m) - REF.point_at(s[-1])
        dt = rollout.times_s[1] - rollout.times_s[0]
        step[2] += (X[-1, 2] - X[-2, 2]) / dt * cfg.hazard_lookahead_m / vmax  # keeps climbing
        line = X[-1] + np.linspace(0.0, 1.0, LOOKAHEAD_SAMPLES + 1)[1:, None] * step  # to come
        line[:, 2] = np.clip(line[:, 2], cfg.min_altitude_m, cfg.max_altitude_m)
        h = np.concatenate([hazard.cost(X[None])[0], hazard.cost(line[None])[0]]).mean()
        assert costs.hazard[p] == pytest.approx(h)
        total = dist.mean() - 2.0 * (s[-1] - s0) / (vmax * horizon)
        total += 0.2 * np.linalg.norm(du) / vmax + h
        assert costs.total[p] == pytest.approx(total)


def test_zero_weight_switches_a_term_off() -> None:
    cfg = TrajectoryLibraryConfig(w_hazard=0.0)
    planner = TrajectoryLibraryPlanner(config=cfg)
    sphere = SphereKeepOutCost([[3.0, 0.0, Z]], 1.0)
    with_h = planner.plan(state([0.0, 0.0, Z], [1.5, 0, 0]), 0.0, PlanningScene(REF, None, sphere))
    without = planner.plan(state([0.0, 0.0, Z], [1.5, 0, 0]), 0.0, OPEN)
    assert with_h.primitive_name == without.primitive_name
    assert with_h.costs["hazard"] == 0.0


class _BadShape:
    def distance_to_nearest(self, points: np.ndarray) -> np.ndarray:
        return np.ones((len(points), 2))


class _Negative:
    def cost(self, points: np.ndarray) -> np.ndarray:
        return -np.ones(np.shape(points)[:-1])


def test_bad_inputs_raise_naming_the_argument() -> None:
    planner = TrajectoryLibraryPlanner()
    st = state([0.0, 0.0, Z])
    with pytest.raises(ValueError, match="reference"):
        PlanningScene([[0, 0, 0], [1, 0, 0]])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^scene: expected a PlanningScene, got ReferencePath"):
        planner.plan(st, 0.0, REF)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="state.position_m"):
        planner.plan(state([np.nan, 0.0, Z]), 0.0, OPEN)
    with pytest.raises(ValueError, match="state.velocity_mps"):
        planner.plan(RobotState(np.zeros(3), np.zeros(2), np.zeros(3), np.zeros(3)), 0.0, OPEN)
    with pytest.raises(ValueError, match="t_s"):
        planner.plan(st, float("nan"), OPEN)
    with pytest.raises(ValueError, match="obstacles"):
        PlanningScene(REF, object())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="obstacles"):
        planner.plan(st, 0.0, PlanningScene(REF, _BadShape()))
    with pytest.raises(ValueError, match="hazard"):
        planner.plan(st, 0.0, PlanningScene(REF, None, _Negative()))
    with pytest.raises(ValueError, match="hazard"):
        PlanningScene(REF, None, object())  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"robot_radius_m": 0.0}, "robot_radius_m"),
        ({"safety_margin_m": -0.1}, "safety_margin_m"),
        ({"w_progress": float("nan")}, "w_progress"),
        ({"replan_hz": 0.0}, "replan_hz"),
        ({"min_altitude_m": 3.0, "max_altitude_m": 2.0}, "min_altitude_m"),
        ({"max_command_speed_mps": -1.0}, "max_command_speed_mps"),
    ],
)
def test_bad_config_raises_naming_the_field(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        TrajectoryLibraryConfig(**kwargs)


def test_commit_longer_than_the_horizon_is_refused() -> None:
    with pytest.raises(ValueError, match="commit_s"):
        TrajectoryLibraryPlanner(config=TrajectoryLibraryConfig(commit_s=3.0))
