"""BoxSet distances: the compiled kernels give the NumPy formulation's numbers."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.sim.core import box_kernels
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.drone.bodies import scenario_boxes
from dfm2.sim.drone.warehouse import generate

pytestmark = pytest.mark.skipif(box_kernels.nearest is None, reason="numba not installed")


def _random_boxes(rng: np.random.Generator, n: int) -> BoxSet:
    return BoxSet(
        rng.uniform(-10.0, 10.0, (n, 3)),
        rng.uniform(0.1, 4.0, (n, 3)),
        rng.uniform(-np.pi, np.pi, n),
    )


def _reference_nearest(boxes: BoxSet, points: np.ndarray):
    d = boxes._signed_distance_numpy(np.asarray(points, dtype=float).reshape(-1, 3))
    idx = np.argmin(d, axis=1)
    return d[np.arange(len(d)), idx], idx


def _probe(boxes: BoxSet, rng: np.random.Generator) -> np.ndarray:
    """Random points, box centres, and points on and just off box faces and corners."""
    c, s = np.cos(boxes.yaws_rad), np.sin(boxes.yaws_rad)
    local = rng.choice([-0.5, 0.5], size=(len(boxes), 3)) * boxes.sizes_m
    local *= rng.choice([1.0, 1.0 - 1e-12, 1.0 + 1e-12, 0.3], size=(len(boxes), 3))
    surface = boxes.centers_m + np.column_stack(
        [c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]]
    )
    return np.vstack([rng.uniform(-12.0, 12.0, (2000, 3)), boxes.centers_m, surface])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernels_equal_the_numpy_formulation_bit_for_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    boxes = _random_boxes(rng, 60)
    pts = _probe(boxes, rng)
    np.testing.assert_array_equal(boxes.signed_distance(pts), boxes._signed_distance_numpy(pts))
    dist, idx = boxes.nearest(pts)
    ref_dist, ref_idx = _reference_nearest(boxes, pts)
    np.testing.assert_array_equal(dist, ref_dist)
    np.testing.assert_array_equal(idx, ref_idx)
    assert idx.dtype == np.int64 and (boxes.signed_distance(pts) < 0).any()
    for p in pts[::50]:  # one point at a time, as the world asks
        d1, i1 = boxes.nearest(p)
        assert (d1[0], i1[0]) == tuple(x[0] for x in _reference_nearest(boxes, p))


def test_kernels_on_a_warehouse_and_its_subsets() -> None:
    boxes = BoxSet.from_boxes(scenario_boxes(generate(3))[0])
    rng = np.random.default_rng(4)
    pts = rng.uniform(0.0, 1.0, (500, 3)) * boxes.centers_m.max(axis=0)
    np.testing.assert_array_equal(boxes.signed_distance(pts), boxes._signed_distance_numpy(pts))
    sub = boxes.subset(np.flatnonzero(boxes.signed_distance(pts[:1])[0] < 3.0))
    for got, want in zip(sub.nearest(pts), _reference_nearest(sub, pts), strict=True):
        np.testing.assert_array_equal(got, want)


def test_ties_nan_and_empty_sets_behave_like_numpy() -> None:
    twins = BoxSet(np.zeros((3, 3)), np.ones((3, 3)), np.zeros(3))  # equal distances
    pts = np.array([[2.0, 0.0, 0.0], [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]])
    for got, want in zip(twins.nearest(pts), _reference_nearest(twins, pts), strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(twins.signed_distance(pts), twins._signed_distance_numpy(pts))
    one_nan = BoxSet(np.array([[0.0, 0, 0], [np.nan, 0, 0]]), np.ones((2, 3)), np.zeros(2))
    p = np.array([[3.0, 0.0, 0.0]])
    for got, want in zip(one_nan.nearest(p), _reference_nearest(one_nan, p), strict=True):
        np.testing.assert_array_equal(got, want)
    empty = BoxSet.from_boxes([])
    assert empty.signed_distance(pts).shape == (3, 0)
    d, i = empty.nearest(pts)
    assert np.all(np.isinf(d)) and np.all(i == -1)
