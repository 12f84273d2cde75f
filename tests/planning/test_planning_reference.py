"""Reference path: projection, arc length, tangent, input checks."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.planning import ReferencePath

L_PATH = [[0.0, 0.0, 1.0], [4.0, 0.0, 1.0], [4.0, 3.0, 1.0]]


def test_length_goal_point_and_tangent() -> None:
    ref = ReferencePath(L_PATH)
    assert ref.length_m == pytest.approx(7.0)
    np.testing.assert_allclose(ref.goal_m, [4.0, 3.0, 1.0])
    np.testing.assert_allclose(ref.point_at(5.0), [4.0, 1.0, 1.0])
    np.testing.assert_allclose(ref.point_at([-1.0, 2.0, 99.0]), [[0, 0, 1], [2, 0, 1], [4, 3, 1]])
    np.testing.assert_allclose(ref.tangent_at([1.0, 6.0]), [[1, 0, 0], [0, 1, 0]])


def test_closest_is_vectorised_over_any_leading_shape() -> None:
    ref = ReferencePath(L_PATH)
    pts = np.array([[[1.0, 0.5, 1.0], [5.0, 2.0, 1.0]], [[-1.0, 0.0, 1.0], [4.0, 5.0, 2.0]]])
    s, d = ref.closest(pts)
    assert s.shape == d.shape == (2, 2)
    np.testing.assert_allclose(s, [[1.0, 6.0], [0.0, 7.0]])
    np.testing.assert_allclose(d, [[0.5, 1.0], [1.0, np.sqrt(5.0)]])
    rng = np.random.default_rng(0)
    X = rng.uniform(-2, 6, (200, 3))
    s, d = ref.closest(X)
    # the projection lies on the path at distance d
    np.testing.assert_allclose(np.linalg.norm(X - ref.point_at(s), axis=1), d, atol=1e-12)


def test_duplicate_waypoints_are_dropped() -> None:
    ref = ReferencePath([[0, 0, 1], [0, 0, 1], [2, 0, 1]])
    assert len(ref.waypoints_m) == 2 and ref.length_m == pytest.approx(2.0)


@pytest.mark.parametrize(
    "waypoints",
    [[[0.0, 0.0, 1.0]], [[0, 0, 1], [0, 0, 1]], [[0, 0], [1, 1]], [[0, 0, np.nan], [1, 0, 0]]],
)
def test_bad_waypoints_raise_naming_the_argument(waypoints: list) -> None:
    with pytest.raises(ValueError, match="waypoints_m"):
        ReferencePath(waypoints)


def test_bad_points_raise_naming_the_argument() -> None:
    with pytest.raises(ValueError, match="points"):
        ReferencePath(L_PATH).closest([[1.0, 2.0]])
