"""Pruned clearance queries agree with brute force wherever a decision depends on them."""

from __future__ import annotations

import numpy as np

from dfm2.planning import BoxObstacles, PointObstacles, PrimitiveLibrary
from dfm2.planning.clearance import sample_clearance


class Counting:
    """Wraps an ObstacleDistance and counts the points queried."""

    def __init__(self, inner: PointObstacles) -> None:
        self.inner, self.points = inner, 0

    def distance_to_nearest(self, points: np.ndarray) -> np.ndarray:
        self.points += len(points)
        return self.inner.distance_to_nearest(points)


def test_pruned_clearance_is_exact_below_the_limit_and_a_bound_above() -> None:
    rng = np.random.default_rng(0)
    lib = PrimitiveLibrary()
    for trial in range(20):
        obstacles = PointObstacles(rng.uniform([-4, -4, 0], [4, 4, 3], size=(300 * trial + 5, 3)))
        start = rng.uniform([-1, -1, 1], [1, 1, 2])
        X = lib.rollout(start, rng.normal(0, 0.7, 3), rng.uniform(-3, 3)).positions_m[:, 1:]
        clear, d0 = sample_clearance(X, start, obstacles, 0.4)
        truth = obstacles.distance_to_nearest(X.reshape(-1, 3)).reshape(X.shape[:2])
        limit = min(0.4, d0)
        assert d0 == obstacles.distance_to_nearest(start[None])[0]
        below = truth < limit
        np.testing.assert_allclose(clear[below], truth[below])
        assert np.all(clear[~below] >= limit - 1e-12)
        assert np.all(clear <= truth + 1e-12)  # always a valid lower bound
        np.testing.assert_array_equal(clear < limit, below)


def test_bounded_queries_give_the_unbounded_result_up_to_each_samples_limit() -> None:
    rng = np.random.default_rng(4)
    lib = PrimitiveLibrary()
    for trial in range(10):
        points = PointObstacles(rng.uniform([-4, -4, 0], [4, 4, 3], size=(200 * trial + 5, 3)))
        plain = Counting(points)  # no distance_to_nearest_below: every query unbounded
        start = rng.uniform([-1, -1, 1], [1, 1, 2])
        X = lib.rollout(start, rng.normal(0, 0.7, 3), rng.uniform(-3, 3)).positions_m[:, 1:]
        limit = 0.4 + rng.exponential(0.8, X.shape[:2])  # one limit per sample (the squeeze)
        clear, d0 = sample_clearance(X, start, points, limit, cap_at_start=False)
        full, d0_full = sample_clearance(X, start, plain, limit, cap_at_start=False)
        truth = points.distance_to_nearest(X.reshape(-1, 3)).reshape(X.shape[:2])
        assert d0 == d0_full
        np.testing.assert_array_equal(np.minimum(clear, limit), np.minimum(full, limit))
        below = truth < limit
        np.testing.assert_array_equal(clear[below], truth[below])
        assert np.all(clear[~below] >= limit[~below]) and np.all(clear <= truth + 1e-12)


def test_open_space_needs_few_queries() -> None:
    lib = PrimitiveLibrary()
    wall = np.stack(np.meshgrid(np.arange(-5, 5, 0.2), [3.0], np.arange(0, 3, 0.2)), -1)
    counting = Counting(PointObstacles(wall.reshape(-1, 3)))
    start = np.array([0.0, 0.0, 1.5])
    X = lib.rollout(start, np.array([1.0, 0.0, 0.0]), 0.0).positions_m[:, 1:]
    sample_clearance(X, start, counting, 0.4)
    assert counting.points < 0.35 * X.shape[0] * X.shape[1]


def test_no_obstacles_at_all() -> None:
    X = np.zeros((3, 4, 3))
    empty = BoxObstacles(np.zeros((0, 3)), np.zeros((0, 3)))
    clear, d0 = sample_clearance(X, np.zeros(3), empty, 0.4)
    assert d0 == np.inf and np.all(clear == np.inf)
