"""Closed loop: the planner's commands integrated with a first-order velocity model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dfm2.disturbance import VoxelKernelField
from dfm2.eval.characterise.synthetic import SyntheticFanConfig, sample_passes
from dfm2.planning import (
    BoxObstacles,
    FieldHazardCost,
    HazardCost,
    ObstacleDistance,
    PlanningScene,
    ReferencePath,
    SphereKeepOutCost,
    TrajectoryLibraryPlanner,
)
from dfm2.types import RobotState

Z = 1.5
REF = ReferencePath([[0.0, 0.0, Z], [12.0, 0.0, Z]])


def fly(
    reference: ReferencePath,
    obstacles: ObstacleDistance | None = None,
    hazard: HazardCost | None = None,
    duration_s: float = 20.0,
    dt_s: float = 0.05,
    tau_s: float = 0.5,
) -> tuple[np.ndarray, list[str], float | None]:
    """Positions (N, 3) flown, planner statuses, and the time the goal was reached."""
    planner = TrajectoryLibraryPlanner()
    scene = PlanningScene(reference, obstacles, hazard)
    x, v = reference.waypoints_m[0].copy(), np.zeros(3)
    yaw, a = 0.0, math.exp(-dt_s / tau_s)
    xs, statuses = [], []
    for k in range(round(duration_s / dt_s)):
        t = k * dt_s
        st = RobotState(x.copy(), v.copy(), np.array([0.0, 0.0, yaw]), np.zeros(3))
        u = planner.step(st, t, scene)
        cmd = u.as_array()[:3]
        x = x + cmd * dt_s + (v - cmd) * tau_s * (1 - a)  # exact first-order response
        v = a * v + (1 - a) * cmd
        yaw += u.yaw_rate_radps * dt_s
        xs.append(x.copy())
        statuses.append(planner.last_status)
        if np.linalg.norm(x - reference.goal_m) < 0.2 and np.linalg.norm(v) < 0.3:
            return np.array(xs), statuses, t + dt_s
    return np.array(xs), statuses, None


def test_empty_world_reaches_the_goal_along_the_reference_at_cruise_speed() -> None:
    xs, _, t_goal = fly(REF)
    assert t_goal is not None
    assert t_goal < REF.length_m / 1.5 + 3.0  # cruise at 1.5 m/s plus start/stop
    assert np.abs(xs[:, 1]).max() < 0.05 and np.abs(xs[:, 2] - Z).max() < 0.05
    mid = (xs[:, 0] > 3.0) & (xs[:, 0] < 9.0)
    speeds = np.linalg.norm(np.diff(xs, axis=0), axis=1) / 0.05
    assert np.median(speeds[mid[1:]]) == pytest.approx(1.5, abs=0.05)


def test_an_l_shaped_reference_is_followed_around_the_corner() -> None:
    ref = ReferencePath([[0.0, 0.0, Z], [6.0, 0.0, Z], [6.0, 6.0, 2.0]])
    xs, _, t_goal = fly(ref, duration_s=30.0)
    assert t_goal is not None
    assert ref.closest(xs)[1].max() < 0.8


def test_a_wall_across_the_path_is_never_hit() -> None:
    wall = BoxObstacles([[5.0, -3.0, 0.0]], [[5.4, 3.0, 5.0]])
    xs, statuses, t_goal = fly(REF, wall, duration_s=12.0)
    assert t_goal is None  # the reference runs into the wall; the local planner holds
    assert wall.distance_to_nearest(xs).min() >= 0.25 + 0.15 - 0.01
    assert "blocked" not in statuses
    assert xs[-1, 0] > 4.0  # it did get close before stopping


def _field_beside_path(where: list[float]) -> VoxelKernelField:
    data = sample_passes(SyntheticFanConfig(), np.random.default_rng(0))
    field = VoxelKernelField().fit(data.centers_m, data.X_m, data.d)
    return field.transfer(data.centers_m - data.centers_m.mean(axis=0) + np.asarray(where))


def test_a_learned_field_beside_the_path_is_given_a_wider_berth() -> None:
    center = np.array([6.0, 1.2, Z])
    hazard = FieldHazardCost([_field_beside_path(list(center))])
    xs_plain, _, t_plain = fly(REF)
    xs_field, _, t_field = fly(REF, hazard=hazard)
    assert t_plain is not None and t_field is not None  # still arrives
    gap_plain = np.linalg.norm(xs_plain - center, axis=1).min()
    gap_field = np.linalg.norm(xs_field - center, axis=1).min()
    assert gap_field > gap_plain + 0.4
    assert hazard.cost(xs_field).sum() < 0.5 * hazard.cost(xs_plain).sum()


def test_a_field_far_from_the_path_changes_nothing() -> None:
    far = FieldHazardCost([_field_beside_path([6.0, 30.0, Z])])
    xs_plain, _, _ = fly(REF, duration_s=4.0)
    xs_far, _, _ = fly(REF, hazard=far, duration_s=4.0)
    np.testing.assert_allclose(xs_far, xs_plain)


def test_a_keep_out_sphere_on_the_path_is_never_entered() -> None:
    sphere = SphereKeepOutCost([[6.0, 0.0, Z]], 1.5)
    xs, _, _ = fly(REF, hazard=sphere, duration_s=20.0)
    gap = np.linalg.norm(xs - [6.0, 0.0, Z], axis=1)
    assert gap.min() >= 1.5 - 0.02
    assert sphere.cost(xs).max() == pytest.approx(0.0, abs=1e-9) or gap.min() >= 1.48
