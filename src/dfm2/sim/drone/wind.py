"""Wind fields of the simulated hazards, vectorised over (n, 3) positions.

All models return air velocity [m/s] in the world frame (ENU) at positions [m].
Hazards of one kind are evaluated together (arrays over hazards), so a warehouse
with twenty sources costs one NumPy pass per kind, not a Python loop.

Fan — axisymmetric turbulent jet (free round jet with a potential core)
    Along the outlet axis u the centreline speed stays at the outlet speed U0 for a
    core length L_c = ``core_diameters``·D, then decays as U0·L_c/s (the classic
    1/s far field of a round jet); across the axis the profile is Gaussian with a
    width growing linearly, σ(s) = D/(2·√2·ln2) + ``spread``·s (spread 0.18:
    axial fans with swirl spread faster than a nozzle jet's ≈ 0.1). Nothing blows
    behind the outlet plane (s < 0), and the flow is cut at ``max_range_diameters``·D.
    A 0.8 m floor fan at 6 m/s gives
    ≈ 6 m/s at 1.5 m and ≈ 3 m/s at 5 m — the measured order of industrial fans.

Vent — vertical plume: the same jet model with its axis along +z (a floor grille
    or duct blowing upward), usually weaker (2–5 m/s).

Window — lateral inflow through an opening of width D in a wall: speed U(t)
    along the window's yaw, uniform across the opening with smooth (Gaussian) edges,
    decaying exponentially into the room with length ``window_decay_m``;
    gusts U(t) = U0·(1 + g·(0.6 sin(2π t/T + φ1) + 0.4 sin(2π·2.7 t/T + φ2))),
    deterministic for a seed.

Blocking: given the world's obstacle boxes, each fan's and window's flow stops at
the first box its axis enters (the rack across the aisle, a parked forklift), so
no wind leaks through racks into the next aisle with no visible cause.

Magnitudes are kept plausible (≤ 10 m/s) and documented in docs/simulator.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.drone.scenario import HazardSpec

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class WindModelConfig:
    """Shape constants of the wind models (see module docstring)."""

    core_diameters: float = 2.0
    spread: float = 0.18
    max_range_diameters: float = 15.0
    window_decay_m: float = 3.0
    window_height_m: float = 1.5


class _Jets:
    """Round jets (fans and vents) as arrays over J sources."""

    def __init__(
        self,
        origins: FloatArray,
        axes: FloatArray,
        speeds: FloatArray,
        diameters: FloatArray,
        blocked_at_m: FloatArray,
        cfg: WindModelConfig,
    ) -> None:
        self.origins, self.axes, self.speeds = origins, axes, speeds
        self.core = cfg.core_diameters * diameters
        self.sigma0 = diameters / (2.0 * np.sqrt(2.0 * np.log(2.0)))
        self.spread = cfg.spread
        self.max_range = np.minimum(cfg.max_range_diameters * diameters, blocked_at_m)

    def __call__(self, positions: FloatArray) -> FloatArray:
        rel = positions[:, None, :] - self.origins[None, :, :]  # (n, J, 3)
        s = np.einsum("njk,jk->nj", rel, self.axes)  # axial distance
        radial = rel - s[..., None] * self.axes[None, :, :]
        r2 = np.einsum("njk,njk->nj", radial, radial)
        s_pos = np.maximum(s, 0.0)
        centre = self.speeds * np.minimum(1.0, self.core / np.maximum(s_pos, 1e-9))
        sigma = self.sigma0 + self.spread * s_pos
        speed = centre * np.exp(-0.5 * r2 / sigma**2)
        speed = np.where((s >= 0.0) & (s <= self.max_range), speed, 0.0)
        return np.einsum("nj,jk->nk", speed, self.axes)


class _Windows:
    """Openings in walls blowing into the room, with gusts, as arrays over W sources."""

    def __init__(
        self,
        origins: FloatArray,
        axes: FloatArray,
        speeds: FloatArray,
        widths: FloatArray,
        gust_fraction: FloatArray,
        gust_period_s: FloatArray,
        phases: FloatArray,
        blocked_at_m: FloatArray,
        cfg: WindModelConfig,
    ) -> None:
        self.origins, self.axes, self.speeds = origins, axes, speeds
        self.half_width, self.half_height = 0.5 * widths, 0.5 * cfg.window_height_m
        self.edge = 0.15 * widths + 0.1
        self.gust, self.period, self.phases = gust_fraction, gust_period_s, phases
        self.decay = cfg.window_decay_m
        self.max_range = blocked_at_m
        # Horizontal direction across the opening (perpendicular to the flow).
        self.lateral = np.stack([-axes[:, 1], axes[:, 0], np.zeros(len(axes))], axis=1)

    def speed_scale(self, t_s: float) -> FloatArray:
        """Gust factor (W,) at time t_s."""
        w = 2.0 * np.pi * t_s / self.period
        g = 0.6 * np.sin(w + self.phases[:, 0]) + 0.4 * np.sin(2.7 * w + self.phases[:, 1])
        return 1.0 + self.gust * g

    def __call__(self, t_s: float, positions: FloatArray) -> FloatArray:
        rel = positions[:, None, :] - self.origins[None, :, :]
        s = np.einsum("njk,jk->nj", rel, self.axes)
        lat = np.abs(np.einsum("njk,jk->nj", rel, self.lateral))
        vert = np.abs(rel[..., 2])
        out_lat = np.maximum(lat - self.half_width, 0.0)
        out_vert = np.maximum(vert - self.half_height, 0.0)
        profile = np.exp(-0.5 * (out_lat**2 + out_vert**2) / self.edge**2)
        speed = (
            self.speeds * self.speed_scale(t_s) * profile * np.exp(-np.maximum(s, 0) / self.decay)
        )
        speed = np.where((s >= 0.0) & (s <= self.max_range), speed, 0.0)
        return np.einsum("nj,jk->nk", speed, self.axes)


class HazardWindField:
    """Sum of the wind of every hazard; callable as ``field(t_s, positions (n, 3))``.

    This is the signature PyFlyt expects of a wind field, so an instance can be
    registered with the simulator directly; it is also what tests and plots use.
    """

    def __init__(
        self,
        hazards: Sequence[HazardSpec],
        rng: np.random.Generator | None = None,
        config: WindModelConfig | None = None,
        obstacles: BoxSet | None = None,
    ) -> None:
        cfg = config or WindModelConfig()
        rng = rng or np.random.default_rng(1)
        self.hazards = tuple(hazards)
        jets = [h for h in self.hazards if h.kind in ("fan", "vent")]
        windows = [h for h in self.hazards if h.kind == "window"]
        unknown = [h.kind for h in self.hazards if h.kind not in ("fan", "vent", "window")]
        if unknown:
            raise ValueError(f"hazards: unknown kind(s) {unknown}")
        blockers = obstacles if obstacles is not None else BoxSet.from_boxes([])

        def outlets(group: list[HazardSpec]) -> tuple[FloatArray, ...]:
            """Origins (K, 3), axes (K, 3), strengths, sizes and blocked distance (K,)."""
            origins = np.array([h.position_m for h in group], dtype=float)
            axes = np.array([_axis(h) for h in group])
            strength = np.array([h.strength_mps for h in group], dtype=float)
            size = np.array([h.size_m for h in group], dtype=float)
            return origins, axes, strength, size, blockers.ray_hit_distance(origins, axes)

        self._jets = None
        if jets:
            origins, axes, strength, size, hit = outlets(jets)
            self._jets = _Jets(origins, axes, strength, size, hit, cfg)
        self._windows = None
        if windows:
            origins, axes, strength, size, hit = outlets(windows)
            self._windows = _Windows(
                origins,
                axes,
                strength,
                size,
                np.array([h.gust_fraction for h in windows], dtype=float),
                np.array([h.gust_period_s for h in windows], dtype=float),
                rng.uniform(0.0, 2.0 * np.pi, size=(len(windows), 2)),
                hit,
                cfg,
            )

    def __call__(self, t_s: float, positions: np.ndarray) -> FloatArray:
        """Air velocity (n, 3) [m/s, world] at positions (n, 3) [m] and time t_s [s]."""
        p = np.asarray(positions, dtype=float).reshape(-1, 3)
        wind = np.zeros_like(p)
        if self._jets is not None:
            wind += self._jets(p)
        if self._windows is not None:
            wind += self._windows(float(t_s), p)
        # Far off a jet the Gaussian underflows to denormals (~1e-158 m/s and below),
        # which PyFlyt's drag model turns into NaN motor commands: flush them to 0.
        wind[np.abs(wind) < 1e-9] = 0.0
        return wind


def _axis(h: HazardSpec) -> FloatArray:
    """Unit flow direction of a hazard: +z for vents, the yaw direction otherwise."""
    if h.kind == "vent":
        return np.array([0.0, 0.0, 1.0])
    return np.array([np.cos(h.yaw_rad), np.sin(h.yaw_rad), 0.0])
