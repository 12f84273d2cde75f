"""Hazard wind fields: shapes, symmetry, decay, gusts, vectorisation."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.sim.drone.scenario import HazardSpec
from dfm2.sim.drone.wind import HazardWindField

FAN = HazardSpec("fan", "floor fan", (0.0, 0.0, 1.5), yaw_rad=0.0, strength_mps=6.0, size_m=0.8)


def _speed(field: HazardWindField, points) -> np.ndarray:
    return np.linalg.norm(field(0.0, np.asarray(points, dtype=float)), axis=1)


def test_fan_jet_decays_along_axis_and_is_zero_behind() -> None:
    field = HazardWindField([FAN])
    s = np.linspace(0.1, 10.0, 50)
    axis_pts = np.stack([s, np.zeros_like(s), np.full_like(s, 1.5)], axis=1)
    speed = _speed(field, axis_pts)
    assert speed[0] == pytest.approx(6.0, rel=1e-6)  # potential core
    assert np.all(np.diff(speed) <= 1e-12) and speed[-1] < 0.3 * speed[0]
    wind = field(0.0, axis_pts)
    np.testing.assert_allclose(wind[:, 1:], 0.0, atol=1e-12)  # blows along +x only
    behind = np.array([[-0.01, 0.0, 1.5], [-2.0, 0.0, 1.5], [-1.0, 0.3, 1.2]])
    np.testing.assert_array_equal(field(0.0, behind), 0.0)


def test_fan_jet_is_axisymmetric_and_falls_off_radially() -> None:
    yawed = HazardSpec("fan", "floor fan", (3.0, -2.0, 1.2), yaw_rad=0.7)
    field = HazardWindField([yawed])
    u = np.array([np.cos(0.7), np.sin(0.7), 0.0])
    perp1 = np.array([-np.sin(0.7), np.cos(0.7), 0.0])
    perp2 = np.array([0.0, 0.0, 1.0])
    centre = np.array(yawed.position_m) + 2.0 * u
    ring = [centre + 0.5 * (np.cos(a) * perp1 + np.sin(a) * perp2) for a in np.linspace(0, 6, 7)]
    speeds = _speed(field, ring)
    np.testing.assert_allclose(speeds, speeds[0], rtol=1e-9)
    assert speeds[0] < _speed(field, [centre])[0]
    assert _speed(field, [centre + 3.0 * perp1])[0] < 1e-3


def test_vent_blows_up_and_window_gusts_into_the_room() -> None:
    vent = HazardSpec("vent", "floor vent", (5.0, 5.0, 0.0), strength_mps=3.0, size_m=0.6)
    window = HazardSpec(
        "window",
        "open window",
        (0.0, 5.0, 1.5),
        yaw_rad=0.0,
        strength_mps=4.0,
        size_m=1.2,
        gust_fraction=0.3,
        gust_period_s=3.0,
    )
    field = HazardWindField([vent, window], rng=np.random.default_rng(3))
    w = HazardWindField([vent])(0.0, np.array([[5.0, 5.0, 1.0]]))[0]
    assert w[2] > 1.0 and abs(w[0]) < 1e-6 and abs(w[1]) < 1e-6
    inside = np.array([[1.0, 5.0, 1.5]])
    series = np.array([field(t, inside)[0, 0] for t in np.linspace(0.0, 6.0, 61)])
    assert series.min() > 0.0 and series.max() - series.min() > 0.3 * 4.0 * np.exp(-1 / 3)
    assert field(0.0, np.array([[-1.0, 5.0, 1.5]]))[0, 0] == 0.0  # outside the wall
    assert _speed(field, [[1.0, 9.0, 1.5]])[0] < 0.05  # beside the opening


def test_many_hazards_and_points_are_vectorised() -> None:
    rng = np.random.default_rng(1)
    hazards = [
        HazardSpec("fan", f"fan {i}", tuple(rng.uniform(0, 20, 3)), yaw_rad=float(i))
        for i in range(20)
    ]
    field = HazardWindField(hazards)
    pts = rng.uniform(0, 20, size=(1000, 3))
    total = field(0.0, pts)
    assert total.shape == (1000, 3)
    parts = sum(HazardWindField([h])(0.0, pts) for h in hazards)
    np.testing.assert_allclose(total, parts, atol=1e-7)  # values < 1e-9 are flushed to 0
    assert HazardWindField([])(0.0, pts).shape == (1000, 3)
    with pytest.raises(ValueError, match="^hazards:"):
        HazardWindField([HazardSpec("tornado", "x", (0.0, 0.0, 0.0))])


def test_jets_stop_at_the_first_obstacle_on_their_axis() -> None:
    from dfm2.sim.core.geometry import BoxSet

    rack = BoxSet.from_boxes([((3.0, 0.0, 2.0), (1.0, 10.0, 4.0), 0.0)])  # face at x = 2.5
    open_field = HazardWindField([FAN])
    walled = HazardWindField([FAN], obstacles=rack)
    before = np.array([[2.0, 0.0, 1.5]])
    beyond = np.array([[4.0, 0.0, 1.5], [6.0, 0.2, 1.5]])
    np.testing.assert_allclose(walled(0.0, before), open_field(0.0, before))
    assert np.all(_speed(open_field, beyond) > 1.0)
    np.testing.assert_array_equal(walled(0.0, beyond), 0.0)
    distances = rack.ray_hit_distance([[0.0, 0.0, 1.5]] * 3, [[1, 0, 0], [-1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(distances, [2.5, np.inf, np.inf])
