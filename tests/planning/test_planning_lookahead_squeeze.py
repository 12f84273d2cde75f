"""The trajectory-library planner's exposure-to-come (hazard lookahead) and squeeze
terms: stopping in front of a hazard is not free, and a predicted push must fit
into the clearance."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.planning import (
    BoxObstacles,
    GaussianHazardCost,
    PlanningScene,
    ReferencePath,
    TrajectoryLibraryConfig,
    TrajectoryLibraryPlanner,
)
from dfm2.types import RobotState

Z = 1.5


def state(x: list[float], v: list[float]) -> RobotState:
    return RobotState(np.array(x, float), np.array(v, float), np.zeros(3), np.zeros(3))


class UniformPush:
    """A displacing hazard: ``push_m`` everywhere with 2 < x < 12 (0 elsewhere)."""

    def __init__(self, push_m: float, displaces: bool = True) -> None:
        self.push_m, self.displaces_m = push_m, displaces

    def cost(self, points):
        x = np.asarray(points, float)[..., 0]
        return np.where((x > 2.0) & (x < 12.0), self.push_m, 0.0)


WALL = BoxObstacles([[-5.0, 1.0, 0.0]], [[30.0, 1.5, 5.0]])  # y ∈ [1, 1.5]
NEAR_WALL = ReferencePath([[0.0, 0.5, Z], [20.0, 0.5, Z]])  # 0.5 m from the wall


def test_squeeze_is_the_push_that_does_not_fit_into_the_clearance() -> None:
    cfg = TrajectoryLibraryConfig()
    planner = TrajectoryLibraryPlanner(config=cfg)
    st = state([3.0, 0.5, Z], [1.0, 0.0, 0.0])
    hazard = UniformPush(0.6)
    rollout, costs = planner.evaluate(st, 0.0, PlanningScene(NEAR_WALL, WALL, hazard))
    limit = cfg.robot_radius_m + cfg.safety_margin_m
    d0 = WALL.distance_to_nearest(st.position_m[None])[0]
    for p in range(0, planner.library.n_primitives, 7):  # the slow reference
        X = rollout.positions_m[p, 1:]
        d = WALL.distance_to_nearest(X)
        push = hazard.cost(X)
        room = np.minimum(d, limit + push) - min(limit, d0)
        assert costs.squeeze[p] == pytest.approx(np.maximum(push - room, 0).mean(), abs=1e-9)
    assert costs.squeeze.max() > 0.3
    still = UniformPush(0.6, displaces=False)
    _, off = planner.evaluate(st, 0.0, PlanningScene(NEAR_WALL, WALL, still))
    assert np.all(off.squeeze == 0)


def test_a_predicted_push_toward_a_wall_keeps_the_robot_farther_from_it() -> None:
    st = state([3.0, 0.5, Z], [1.0, 0.0, 0.0])
    y_end = {}
    for displaces in (False, True):
        planner = TrajectoryLibraryPlanner()
        plan = planner.plan(st, 0.0, PlanningScene(NEAR_WALL, WALL, UniformPush(0.6, displaces)))
        y_end[displaces] = plan.positions_m[-1, 1]
    assert y_end[True] < y_end[False] - 0.2, y_end  # room for the push


def test_the_exposure_still_to_come_stops_the_robot_waiting_in_front_of_a_hazard() -> None:
    ref = ReferencePath([[0.0, 0.0, Z], [20.0, 0.0, Z]])
    # A hazard that cannot be avoided: across the path and every height, 2.5–4.5 m ahead.
    centers = [
        [x, y, z]
        for x in (2.5, 3.5, 4.5)
        for y in (-2.0, -1.0, 0.0, 1.0, 2.0)
        for z in (0.5, 1.5, 2.5, 3.5, 4.5)
    ]
    hazard = GaussianHazardCost(centers, 0.8, 1.0)
    st = state([0.0, 0.0, Z], [0.3, 0.0, 0.0])
    names = {}
    for lookahead in (0.0, 4.0):
        cfg = TrajectoryLibraryConfig(w_hazard=10.0, hazard_lookahead_m=lookahead)
        plan = TrajectoryLibraryPlanner(config=cfg).plan(st, 0.0, PlanningScene(ref, None, hazard))
        names[lookahead] = plan.primitive_name
    assert names[0.0] in ("stop", "rewind"), names  # exposure only along the primitive
    assert names[4.0] not in ("stop", "rewind"), names  # waiting does not avoid it


def test_bad_lookahead_is_refused() -> None:
    with pytest.raises(ValueError, match="^hazard_lookahead_m"):
        TrajectoryLibraryConfig(hazard_lookahead_m=-1.0)
