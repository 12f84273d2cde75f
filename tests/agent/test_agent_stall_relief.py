"""The fast loop relaxes the hazard term while the robot makes no progress to the goal."""

import numpy as np
import pytest

from dfm2.agent.config import AgentConfig
from dfm2.agent.fast_loop import FastLoop
from dfm2.library import DangerLibrary
from dfm2.planning import ReferencePath


def _fast(goal_tolerance_m: float = 0.0, **overrides: float) -> FastLoop:
    config = AgentConfig(method="droan-gl", hazard_term="none", slow_loop=False)
    config = config.with_overrides(**overrides)
    fast = FastLoop(config, DangerLibrary("test", 4), None)
    path = ReferencePath([[0.0, 0.0, 1.5], [10.0, 0.0, 1.5]])
    fast.reset(path, perceive=False, goal_tolerance_m=goal_tolerance_m)
    return fast


def test_relief_halves_every_stalled_window_and_recovers_a_step_per_moving_window() -> None:
    fast = _fast(goal_fade_radius_m=0.0)
    hover = np.array([6.0, 0.0, 1.5])
    weights = [fast.hazard_relief(hover, t) for t in np.arange(0.0, 15.01, 0.5)]
    assert weights[0] == 1.0 and weights[9] == 1.0  # t = 4.5 s: not stalled yet
    assert weights[10] == 0.5 and weights[20] == 0.25 and weights[30] == 0.125
    # 1 m closer within the next window: still relieved until that window is judged ...
    assert fast.hazard_relief(np.array([7.0, 0.0, 1.5]), 17.0) == 0.125
    # ... then one step back per window with progress, never above 1.
    assert fast.hazard_relief(np.array([7.5, 0.0, 1.5]), 20.0) == 0.25
    assert fast.hazard_relief(np.array([8.0, 0.0, 1.5]), 25.0) == 0.5
    assert fast.hazard_relief(np.array([8.6, 0.0, 1.5]), 30.0) == 1.0
    assert fast.hazard_relief(np.array([9.2, 0.0, 1.5]), 35.0) == 1.0


def test_slow_progress_above_the_threshold_is_not_a_stall() -> None:
    fast = _fast()
    xs = np.linspace(0.0, 8.0, 41)  # 0.2 m per 0.5 s
    assert all(
        fast.hazard_relief(np.array([x, 0.0, 1.5]), 0.5 * i) == 1.0 for i, x in enumerate(xs)
    )


def test_zero_window_switches_it_off() -> None:
    fast = _fast(stall_window_s=0.0)
    assert all(fast.hazard_relief(np.array([6.0, 0.0, 1.5]), t) == 1.0 for t in range(60))


def test_weight_fades_to_zero_over_the_goal_horizontally() -> None:
    fast = _fast(stall_window_s=0.0)  # goal (10, 0, 1.5), fade radius 2 m
    assert fast.hazard_relief(np.array([7.0, 0.0, 1.5]), 0.0) == 1.0
    assert fast.hazard_relief(np.array([9.0, 0.0, 1.5]), 0.0) == pytest.approx(0.5)
    # 2 m above the goal: horizontally there, so the descent is not penalised
    assert fast.hazard_relief(np.array([10.0, 0.2, 3.5]), 0.0) == pytest.approx(0.1)
    off = _fast(stall_window_s=0.0, goal_fade_radius_m=0.0)
    assert off.hazard_relief(np.array([10.0, 0.2, 3.5]), 0.0) == 1.0
    # with a goal tolerance the weight is 0 once the robot is horizontally within it
    tol = _fast(goal_tolerance_m=0.5, stall_window_s=0.0)
    assert tol.hazard_relief(np.array([9.0, 0.0, 1.5]), 0.0) == pytest.approx(0.5 / 1.5)
    assert tol.hazard_relief(np.array([10.3, 0.3, 2.2]), 0.0) == 0.0
    assert tol.hazard_relief(np.array([7.0, 0.0, 1.5]), 0.0) == 1.0
    stalled = _fast()  # the two combine as the smaller weight
    for t in np.arange(0.0, 10.01, 0.5):
        w = stalled.hazard_relief(np.array([9.0, 0.0, 1.5]), t)
    assert w == pytest.approx(0.25)


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan")])
def test_bad_relief_is_refused_by_name(bad: float) -> None:
    with pytest.raises(ValueError, match=r"^planner\.stall_relief:"):
        AgentConfig().with_overrides(stall_relief=bad)


def test_relaxed_cost_scales_soft_costs_and_keeps_keep_outs_hard() -> None:
    from dfm2.planning import KEEP_OUT_COST, RelaxedCost, SphereKeepOutCost

    class Field:
        displaces_m = True

        def cost(self, points):
            return np.linalg.norm(np.asarray(points, float), axis=-1)

    relaxed = RelaxedCost(Field(), 0.25)
    assert relaxed.displaces_m
    np.testing.assert_allclose(
        relaxed.cost(np.array([[2.0, 0.0, 0.0], [0.0, 4.0, 0.0]])), [0.5, 1.0]
    )
    sphere = RelaxedCost(SphereKeepOutCost([[0.0, 0.0, 0.0]], 1.0), 0.1)
    assert not sphere.displaces_m
    assert sphere.cost(np.array([[0.2, 0.0, 0.0]]))[0] >= KEEP_OUT_COST
    with pytest.raises(ValueError, match="scale"):
        RelaxedCost(Field(), 2.0)
