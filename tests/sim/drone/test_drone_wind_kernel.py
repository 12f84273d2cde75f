"""The compiled wind field against its NumPy formulation (the reference below).

The reference is the field as it was written before the kernel: two dozen array
operations per hazard kind over (n, hazards) arrays. The kernel must give the same
numbers — bit for bit where NumPy's exp/sin are the C library's, within rounding
otherwise — including at and beyond the cut-offs it uses to skip hazards.
"""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.drone.bodies import scenario_boxes
from dfm2.sim.drone.scenario import HazardSpec
from dfm2.sim.drone.warehouse import generate
from dfm2.sim.drone.wind import HazardWindField, WindModelConfig, _axis


class ReferenceWindField:
    """The hazard wind field as NumPy array operations over (n, hazards)."""

    def __init__(self, hazards, rng, obstacles=None) -> None:
        blockers = obstacles if obstacles is not None else BoxSet.from_boxes([])
        self.jets = [h for h in hazards if h.kind in ("fan", "vent")]
        self.windows = [h for h in hazards if h.kind == "window"]
        self.cfg = WindModelConfig()
        for name, group in (("jet", self.jets), ("win", self.windows)):
            if not group:
                continue
            o = np.array([h.position_m for h in group], dtype=float)
            ax = np.array([_axis(h) for h in group])
            setattr(self, f"{name}_o", o)
            setattr(self, f"{name}_ax", ax)
            setattr(self, f"{name}_u0", np.array([h.strength_mps for h in group], dtype=float))
            setattr(self, f"{name}_d", np.array([h.size_m for h in group], dtype=float))
            setattr(self, f"{name}_hit", blockers.ray_hit_distance(o, ax))
        if self.windows:
            self.gust = np.array([h.gust_fraction for h in self.windows], dtype=float)
            self.period = np.array([h.gust_period_s for h in self.windows], dtype=float)
            self.phases = rng.uniform(0.0, 2.0 * np.pi, size=(len(self.windows), 2))

    def _jet_wind(self, p: np.ndarray) -> np.ndarray:
        c, ax = self.cfg, self.jet_ax
        core = c.core_diameters * self.jet_d
        sigma0 = self.jet_d / (2.0 * np.sqrt(2.0 * np.log(2.0)))
        reach = np.minimum(c.max_range_diameters * self.jet_d, self.jet_hit)
        rel = p[:, None, :] - self.jet_o[None, :, :]
        s = np.einsum("njk,jk->nj", rel, ax)
        radial = rel - s[..., None] * ax[None, :, :]
        r2 = np.einsum("njk,njk->nj", radial, radial)
        s_pos = np.maximum(s, 0.0)
        centre = self.jet_u0 * np.minimum(1.0, core / np.maximum(s_pos, 1e-9))
        sigma = sigma0 + c.spread * s_pos
        speed = centre * np.exp(-0.5 * r2 / sigma**2)
        speed = np.where((s >= 0.0) & (s <= reach), speed, 0.0)
        return np.einsum("nj,jk->nk", speed, ax)

    def _window_wind(self, t_s: float, p: np.ndarray) -> np.ndarray:
        c, ax = self.cfg, self.win_ax
        lateral = np.stack([-ax[:, 1], ax[:, 0], np.zeros(len(ax))], axis=1)
        edge = 0.15 * self.win_d + 0.1
        w = 2.0 * np.pi * t_s / self.period
        g = 0.6 * np.sin(w + self.phases[:, 0]) + 0.4 * np.sin(2.7 * w + self.phases[:, 1])
        rel = p[:, None, :] - self.win_o[None, :, :]
        s = np.einsum("njk,jk->nj", rel, ax)
        lat = np.abs(np.einsum("njk,jk->nj", rel, lateral))
        out_lat = np.maximum(lat - 0.5 * self.win_d, 0.0)
        out_vert = np.maximum(np.abs(rel[..., 2]) - 0.5 * c.window_height_m, 0.0)
        profile = np.exp(-0.5 * (out_lat**2 + out_vert**2) / edge**2)
        decay = np.exp(-np.maximum(s, 0) / c.window_decay_m)
        speed = self.win_u0 * (1.0 + self.gust * g) * profile * decay
        speed = np.where((s >= 0.0) & (s <= self.win_hit), speed, 0.0)
        return np.einsum("nj,jk->nk", speed, ax)

    def __call__(self, t_s: float, positions) -> np.ndarray:
        p = np.asarray(positions, dtype=float).reshape(-1, 3)
        wind = np.zeros_like(p)
        if self.jets:
            wind += self._jet_wind(p)
        if self.windows:
            wind += self._window_wind(float(t_s), p)
        wind[np.abs(wind) < 1e-9] = 0.0
        return wind


def _pair(hazards, seed: int, obstacles=None):
    """(kernel field, reference field) built from the same hazards and seed."""
    new = HazardWindField(hazards, rng=np.random.default_rng(seed), obstacles=obstacles)
    ref = ReferenceWindField(hazards, np.random.default_rng(seed), obstacles)
    return new, ref


def _probe_points(ref: ReferenceWindField, rng: np.random.Generator, size_m) -> np.ndarray:
    """Uniform points in the hall plus, for every hazard, points just before and past
    its outlet plane and its reach, on and off its axis, and far away."""
    pts = [rng.uniform(0.0, 1.0, size=(4000, 3)) * np.asarray(size_m)]
    outlets = []
    if ref.jets:
        reach = np.minimum(ref.cfg.max_range_diameters * ref.jet_d, ref.jet_hit)
        outlets += zip(ref.jet_o, ref.jet_ax, reach, strict=True)
    if ref.windows:
        outlets += zip(ref.win_o, ref.win_ax, ref.win_hit, strict=True)
    for o, ax, reach in outlets:
        reach = min(reach, 60.0)  # an unblocked window blows forever
        side = np.cross(ax, [0.0, 0.0, 1.0] if abs(ax[2]) < 0.9 else [1.0, 0.0, 0.0])
        for s in (-1e-6, 0.0, 1e-6, 0.5 * reach, reach - 1e-9, reach, reach + 1e-6, reach + 1):
            pts.append(o + s * ax + rng.normal(0.0, 1.0, size=(20, 1)) * side)
            pts.append((o + s * ax)[None, :])
        pts.append(o + rng.normal(0.0, 40.0, size=(50, 3)))  # far away: underflow, flush
    return np.vstack(pts)


def _assert_same(new: np.ndarray, ref: np.ndarray) -> None:
    """Equal within rounding (bit-identical where np.exp/np.sin are libm's), with the
    same exact zeros."""
    np.testing.assert_allclose(new, ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(new == 0.0, ref == 0.0)


@pytest.mark.parametrize("seed", [1, 3, 7, 100_001])
def test_kernel_matches_the_numpy_field_on_seeded_warehouses(seed: int) -> None:
    scenario = generate(seed)
    boxes, _ = scenario_boxes(scenario)
    new, ref = _pair(scenario.hazards, seed, BoxSet.from_boxes(boxes))
    assert ref.jets and ref.windows and np.isfinite(ref.jet_hit).any()
    rng = np.random.default_rng(seed)
    pts = _probe_points(ref, rng, scenario.world.size_m)
    for t in (0.0, 0.37, 12.5, float(rng.uniform(0, 100))):
        expected = ref(t, pts)
        assert np.count_nonzero(expected.any(axis=1)) > 500  # the probe reaches the flows
        _assert_same(new(t, pts), expected)
    for p in pts[::97]:  # one point at a time, as PyFlyt asks
        _assert_same(new(3.0, p[None, :]), ref(3.0, p[None, :]))


def test_kernel_matches_the_numpy_field_for_one_kind_or_none() -> None:
    fan = HazardSpec("fan", "fan", (0.0, 0.0, 1.5), yaw_rad=0.3, strength_mps=6.0, size_m=0.8)
    vent = HazardSpec("vent", "vent", (2.0, 1.0, 0.0), strength_mps=3.0, size_m=0.6)
    window = HazardSpec("window", "w", (0.0, 5.0, 1.5), yaw_rad=-0.4, strength_mps=4.0, size_m=1.2)
    rng = np.random.default_rng(5)
    pts = rng.uniform(-15.0, 15.0, size=(3000, 3))
    for hazards in ([fan], [vent], [window], [], [window, fan, vent, window]):
        new, ref = _pair(hazards, 2)
        _assert_same(new(1.7, pts), ref(1.7, pts))
    assert HazardWindField([])(0.0, pts[:4]).tolist() == [[0.0] * 3] * 4


def test_kernel_takes_positions_in_any_layout_and_dtype() -> None:
    new, ref = _pair([HazardSpec("fan", "fan", (0.0, 0.0, 1.5), strength_mps=6.0)], 1)
    s = np.linspace(0.1, 12.0, 40)
    line = np.asfortranarray(np.column_stack([s, 0.1 * s, np.full_like(s, 1.5)]))
    np.testing.assert_array_equal(new(0.0, line), new(0.0, np.ascontiguousarray(line)))
    np.testing.assert_array_equal(new(0.0, line[3]), new(0.0, line[3:4]))
    np.testing.assert_array_equal(new(0.0, line[::3]), ref(0.0, line[::3]))
    single = line.astype(np.float32)
    _assert_same(new(0, single), ref(0, single))
