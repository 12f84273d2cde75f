"""Wind fields of the simulated hazards, vectorised over (n, 3) positions.

All models return air velocity [m/s] in the world frame (ENU) at positions [m].
Each hazard's shape constants are tabulated once, at construction (one row per
hazard); a call is one compiled pass over points × hazards
(:mod:`dfm2.sim.drone.wind_kernel`, ≈ 2 µs for PyFlyt's one point in a 25-hazard
warehouse, against ≈ 150 µs for the former NumPy formulation).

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

from dfm2._checks import check_number_fields
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.drone.scenario import HazardSpec
from dfm2.sim.drone.wind_kernel import JET_COLS, WINDOW_COLS, hazard_wind

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class WindModelConfig:
    """Shape constants of the wind models (see module docstring)."""

    core_diameters: float = 2.0
    spread: float = 0.18
    max_range_diameters: float = 15.0
    window_decay_m: float = 3.0
    window_height_m: float = 1.5

    def __post_init__(self) -> None:
        check_number_fields(self, ("core_diameters",))
        strict = ("spread", "max_range_diameters", "window_decay_m", "window_height_m")
        check_number_fields(self, strict, strict=True)


def _jet_table(
    origins: FloatArray,
    axes: FloatArray,
    speeds: FloatArray,
    diameters: FloatArray,
    blocked_at_m: FloatArray,
    cfg: WindModelConfig,
) -> FloatArray:
    """(J, 11) constants of J round jets (fans and vents), one row each: origin (3)
    [m], unit axis (3), outlet speed U0 [m/s], core length L_c [m], σ0 [m], spread,
    reach [m] (the 15 D cut or the first box on the axis, whichever is nearer)."""
    core = cfg.core_diameters * diameters
    sigma0 = diameters / (2.0 * np.sqrt(2.0 * np.log(2.0)))
    spread = np.full(len(origins), cfg.spread)
    reach = np.minimum(cfg.max_range_diameters * diameters, blocked_at_m)
    cols = [speeds, core, sigma0, spread, reach]
    return np.column_stack([origins, axes, *cols]).reshape(-1, JET_COLS)


def _window_table(
    origins: FloatArray,
    axes: FloatArray,
    speeds: FloatArray,
    widths: FloatArray,
    gust_fraction: FloatArray,
    gust_period_s: FloatArray,
    phases: FloatArray,
    blocked_at_m: FloatArray,
    cfg: WindModelConfig,
) -> FloatArray:
    """(W, 19) constants of W windows, one row each: origin (3) [m], unit flow axis
    (3), lateral axis (3, horizontal, across the opening), U0 [m/s], half width,
    half height, edge width [m], gust fraction g, gust period T [s], phases φ1, φ2
    [rad], decay length [m], reach [m] (the first box on the axis)."""
    n = len(origins)
    lateral = np.column_stack([-axes[:, 1], axes[:, 0], np.zeros(n)])
    cols = [
        speeds,
        0.5 * widths,
        np.full(n, 0.5 * cfg.window_height_m),
        0.15 * widths + 0.1,
        gust_fraction,
        gust_period_s,
        phases[:, 0],
        phases[:, 1],
        np.full(n, cfg.window_decay_m),
        blocked_at_m,
    ]
    return np.column_stack([origins, axes, lateral, *cols]).reshape(-1, WINDOW_COLS)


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

        self._jets = np.zeros((0, JET_COLS))
        if jets:
            self._jets = _jet_table(*outlets(jets), cfg)
        self._windows = np.zeros((0, WINDOW_COLS))
        if windows:
            origins, axes, strength, size, hit = outlets(windows)
            self._windows = _window_table(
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
        """Air velocity (n, 3) [m/s, world] at positions (n, 3) [m] and time t_s [s].

        Components below 1e-9 m/s are flushed to 0: far off a jet the Gaussian
        underflows to denormals (~1e-158 m/s), which PyFlyt's drag model turns into
        NaN motor commands."""
        p = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
        return hazard_wind(float(t_s), p, self._jets, self._windows)


def _axis(h: HazardSpec) -> FloatArray:
    """Unit flow direction of a hazard: +z for vents, the yaw direction otherwise."""
    if h.kind == "vent":
        return np.array([0.0, 0.0, 1.0])
    return np.array([np.cos(h.yaw_rad), np.sin(h.yaw_rad), 0.0])
