"""Commitment rule, tracking command and the ν reference x_plan(t)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dfm2.planning import (
    BoxObstacles,
    Plan,
    PlanningScene,
    ReferencePath,
    SphereKeepOutCost,
    TrajectoryLibraryConfig,
    TrajectoryLibraryPlanner,
)
from dfm2.types import RobotState

Z = 1.5
REF = ReferencePath([[0.0, 0.0, Z], [30.0, 0.0, Z]])
OPEN = PlanningScene(REF)  # the reference alone: no obstacles, no hazard


def state(x: np.ndarray, v: np.ndarray | None = None, yaw: float = 0.0) -> RobotState:
    v = np.zeros(3) if v is None else v
    return RobotState(
        np.asarray(x, float), np.asarray(v, float), np.array([0, 0, yaw]), np.zeros(3)
    )


def follow(planner: TrajectoryLibraryPlanner, t: float) -> RobotState:
    """The state exactly on the committed plan at t (a perfectly tracking robot)."""
    c = planner.committed
    assert c is not None
    k = int(np.searchsorted(c.times_s, t - c.start_time_s - 1e-9))
    return state(c.position_at(t), c.velocities_mps[min(k, len(c.times_s) - 1)])


def test_a_plan_is_kept_for_commit_s_then_replaced() -> None:
    planner = TrajectoryLibraryPlanner()
    planner.step(state([0.0, 0.0, Z]), 0.0, OPEN)
    first = planner.committed
    assert first is not None and first.start_time_s == 0.0
    for t in np.arange(0.05, 1.0, 0.05):
        planner.step(follow(planner, t), float(t), OPEN)
        assert planner.committed is first
    planner.step(follow(planner, 1.0), 1.0, OPEN)
    assert planner.committed is not first and planner.committed.start_time_s == 1.0


def test_needs_replan_every_period_and_when_little_is_left() -> None:
    cfg = TrajectoryLibraryConfig(replan_hz=5.0, commit_s=1.0)
    planner = TrajectoryLibraryPlanner(config=cfg)
    assert planner.needs_replan(0.0)
    planner.step(state([0.0, 0.0, Z]), 0.0, OPEN)
    assert not planner.needs_replan(0.1)
    assert planner.needs_replan(0.2)
    planner.step(follow(planner, 0.2), 0.2, OPEN)
    assert not planner.needs_replan(0.3)
    assert planner.needs_replan(1.05)  # < commit_s left of the 2 s plan


def test_a_plan_that_becomes_infeasible_is_dropped_at_the_next_check() -> None:
    planner = TrajectoryLibraryPlanner()
    planner.step(state([0.0, 0.0, Z], np.array([1.5, 0, 0])), 0.0, OPEN)
    first = planner.committed
    wall = BoxObstacles([[2.0, -3.0, 0.0]], [[2.4, 3.0, 5.0]])  # appears on the committed path
    planner.step(follow(planner, 0.1), 0.1, PlanningScene(REF, wall))
    assert planner.committed is first  # not yet due for a check
    planner.step(follow(planner, 0.2), 0.2, PlanningScene(REF, wall))
    new = planner.committed
    assert new is not first and new.start_time_s == 0.2
    assert wall.distance_to_nearest(new.positions_m[1:]).min() >= 0.4


def test_a_new_keep_out_sphere_also_breaks_the_commitment() -> None:
    planner = TrajectoryLibraryPlanner()
    planner.step(state([0.0, 0.0, Z], np.array([1.5, 0, 0])), 0.0, OPEN)
    first = planner.committed
    hard = SphereKeepOutCost([[2.5, 0.0, Z]], 0.5, inside_cost=np.inf)
    planner.step(follow(planner, 0.2), 0.2, PlanningScene(REF, None, hard))
    assert planner.committed is not first
    assert np.isfinite(hard.cost(planner.committed.positions_m)).all()


def test_a_soft_keep_out_sphere_on_the_committed_path_breaks_it_too() -> None:
    planner = TrajectoryLibraryPlanner()
    planner.step(state([0.0, 0.0, Z], np.array([1.5, 0, 0])), 0.0, OPEN)
    first = planner.committed
    soft = SphereKeepOutCost([[2.5, 0.0, Z]], 0.5)
    planner.step(follow(planner, 0.2), 0.2, PlanningScene(REF, None, soft))
    assert planner.committed is not first
    assert soft.cost(planner.committed.positions_m).max() == 0.0
    far = SphereKeepOutCost([[2.5, 5.0, Z]], 0.5)  # not on the plan: commitment holds
    kept = planner.committed
    planner.step(follow(planner, 0.4), 0.4, PlanningScene(REF, None, far))
    assert planner.committed is kept


def test_a_robot_pushed_far_off_the_plan_replans_from_where_it_is() -> None:
    planner = TrajectoryLibraryPlanner()
    planner.step(state([0.0, 0.0, Z]), 0.0, OPEN)
    first = planner.committed
    pushed = state(first.position_at(0.4) + [0.0, 1.2, 0.0])
    planner.step(pushed, 0.4, OPEN)
    assert planner.committed is not first
    np.testing.assert_allclose(planner.committed.position_at(0.4), pushed.position_m)


def test_nu_against_the_committed_plan_grows_with_the_push() -> None:
    planner = TrajectoryLibraryPlanner()
    planner.step(state([0.0, 0.0, Z]), 0.0, OPEN)
    plan = planner.committed
    push = np.array([0.0, 0.3, 0.0])
    x_obs = plan.position_at(0.6) + push
    planner.step(state(x_obs), 0.6, OPEN)
    assert planner.committed is plan  # a 0.3 m push keeps the commitment
    nu = np.linalg.norm(x_obs - planner.committed.position_at(0.6))
    assert nu == pytest.approx(0.3)


def test_command_is_plan_setpoint_plus_position_feedback_and_faces_travel() -> None:
    cfg = TrajectoryLibraryConfig(position_gain_per_s=2.0, yaw_gain_per_s=1.0)
    planner = TrajectoryLibraryPlanner(config=cfg)
    plan = planner.plan(state([0.0, 0.0, Z], np.array([1.5, 0, 0])), 0.0, OPEN)
    assert plan is not None
    x_obs = plan.position_at(0.5) + [0.0, -0.2, 0.1]
    cmd = planner.command(plan, 0.5, state(x_obs, yaw=0.3))
    expect = plan.command_at(0.5) + 2.0 * np.array([0.0, 0.2, -0.1])
    np.testing.assert_allclose(cmd.as_array()[:3], expect, atol=1e-12)
    assert cmd.yaw_rate_radps == pytest.approx(plan.yaw_rate_radps - 0.3)
    assert planner.command(None, 0.5, state(x_obs)).as_array().tolist() == [0, 0, 0, 0]
    fast = planner.command(plan, 0.5, state(x_obs + [-10.0, 0, 0]))
    assert math.hypot(fast.vx_mps, fast.vy_mps) <= cfg.max_command_speed_mps + 1e-12


def test_blocked_commits_a_hold_plan_that_is_rechecked_every_period() -> None:
    closed = BoxObstacles(
        [[-5, 0.75, 0], [-5, -3, 0], [0.9, -3, 0], [-3, -3, 0]],
        [[5, 3, 5], [5, -0.75, 5], [3, 3, 5], [-0.3, 3, 5]],
    )
    planner = TrajectoryLibraryPlanner()
    x0 = np.array([0.0, 0.0, Z])
    cmd = planner.step(state(x0, np.array([1.5, 0, 0])), 0.0, PlanningScene(REF, closed))
    assert planner.last_status == "blocked" and planner.committed.status == "hold"
    np.testing.assert_allclose(planner.committed.position_at(0.7), x0)
    np.testing.assert_allclose(cmd.as_array()[:3], 0.0)
    planner.step(state(x0), 0.2, OPEN)  # the way opens: replanned at the next check
    assert planner.committed.status == "ok"


def test_time_going_backwards_is_refused() -> None:
    planner = TrajectoryLibraryPlanner()
    planner.step(state([0.0, 0.0, Z]), 1.0, OPEN)
    with pytest.raises(ValueError, match="t_s"):
        planner.step(state([0.0, 0.0, Z]), 0.5, OPEN)
    planner.reset()
    planner.step(state([0.0, 0.0, Z]), 0.5, OPEN)


def test_plan_validates_its_arrays() -> None:
    t = np.arange(3) * 0.1
    ok = np.zeros((3, 3))
    with pytest.raises(ValueError, match="times_s"):
        Plan(0.0, t + 0.1, ok, ok, ok)
    with pytest.raises(ValueError, match="positions_m"):
        Plan(0.0, t, np.zeros((2, 3)), ok, ok)
    with pytest.raises(ValueError, match="start_time_s"):
        Plan(float("nan"), t, ok, ok, ok)
    plan = Plan(2.0, t, np.c_[t, t, t], ok, np.c_[t, t, t])
    np.testing.assert_allclose(plan.position_at([1.0, 2.05, 9.0]), [[0] * 3, [0.05] * 3, [0.2] * 3])
    np.testing.assert_allclose(plan.command_at(2.15), [0.1] * 3)
    assert plan.remaining_s(2.05) == pytest.approx(0.15)
