"""The motion-primitive library and its batched rollout.

A primitive is a velocity setpoint sequence u(t) [m/s, world ENU]: a constant
horizontal speed ``s`` along a heading that starts at ``base + offset`` and turns
at the yaw rate ``ω``, plus a constant climb rate ``c``:

    u(t) = s·[cos ψ(t), sin ψ(t), 0] + [0, 0, c],    ψ(t) = ψ_base + offset + ω·t.

The robot's velocity loop is modelled as first order with time constant τ
(``response_s`` horizontally, ``vertical_response_s`` vertically, PX4-like):
v̇ = (u − v)/τ per axis, starting from the robot's current velocity. The setpoint is
held constant over each step dt (zero-order hold) and the ODE is integrated exactly,
so a primitive whose setpoint equals the current velocity travels exactly u·t and
one started at rest lags by τ(1 − e^{−t/τ}).

Exact discretisation with a = e^{−dt/τ}:

    v_{k+1} = a v_k + (1 − a) u_k,    x_{k+1} = x_k + u_k dt + (v_k − u_k) τ (1 − a).

The rollout solves the recursion in closed form (a lower-triangular (T, T−1) per axis
filter matrix applied to all P primitives with one ``einsum``, positions by
``cumsum``), so there is no Python loop over primitives or time steps.

Besides the speed × yaw-rate × climb × heading-offset grid the library always holds
``stop`` (u = 0: hover where the velocity lag leaves you), hover-and-climb rows
when 0 is among the speeds, and ``rewind``: back along the current velocity at
``rewind_speed_mps`` (along −heading of the base when the robot is nearly still).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2._checks import as_float_array, check_positive

FloatArray = NDArray[np.float64]

__all__ = ["PrimitiveLibrary", "PrimitiveLibraryConfig", "Rollout"]

_QUARTER = math.pi / 4


@dataclass(frozen=True)
class PrimitiveLibraryConfig:
    """Settings of :class:`PrimitiveLibrary`.

    horizon_s, dt_s: rollout length and sample spacing [s] (horizon a multiple of dt).
    speeds_mps: horizontal speeds [m/s] (≥ 0; 0 adds hover-and-climb rows).
    yaw_rates_radps: heading turn rates [rad/s].
    climb_rates_mps: vertical speeds [m/s] (+ up).
    heading_offsets_rad: initial heading relative to the base heading [rad] (the
        planner uses the reference path's direction as base).
    response_s: time constant τ of the modelled horizontal velocity loop [s].
    vertical_response_s: τ of the vertical loop [s] (None: ``response_s``). PyFlyt's
        QuadX reaches a commanded climb rate within ~0.05 s but a horizontal speed
        only after ~0.75 s (measured, docs/planning.md); with one τ = 0.5 s for both,
        every climb ran 0.25 m ahead of its plan and read as disturbance.
    rewind_speed_mps: speed of the rewind primitive [m/s].
    still_speed_mps: below this speed [m/s] the rewind goes along −base heading.
    """

    horizon_s: float = 2.0
    dt_s: float = 0.1
    speeds_mps: tuple[float, ...] = (0.0, 0.5, 1.0, 1.5)
    yaw_rates_radps: tuple[float, ...] = (-0.6, -0.3, 0.0, 0.3, 0.6)
    climb_rates_mps: tuple[float, ...] = (-0.5, 0.0, 0.5)
    heading_offsets_rad: tuple[float, ...] = (-2 * _QUARTER, -_QUARTER, 0.0, _QUARTER, 2 * _QUARTER)
    response_s: float = 0.5
    vertical_response_s: float | None = 0.05
    rewind_speed_mps: float = 0.5
    still_speed_mps: float = 0.05

    def __post_init__(self) -> None:
        check_positive(self.horizon_s, "horizon_s")
        check_positive(self.dt_s, "dt_s")
        steps = self.horizon_s / self.dt_s
        if steps < 1 - 1e-9 or abs(steps - round(steps)) > 1e-6:
            raise ValueError(
                f"horizon_s: must be a positive multiple of dt_s={self.dt_s}, got {self.horizon_s}"
            )
        for name in ("speeds_mps", "yaw_rates_radps", "climb_rates_mps", "heading_offsets_rad"):
            v = as_float_array(getattr(self, name), name, ndim=1, min_rows=1)
            if name == "speeds_mps" and np.any(v < 0):
                raise ValueError(f"speeds_mps: must be >= 0, got {self.speeds_mps}")
        check_positive(self.response_s, "response_s")
        if self.vertical_response_s is not None:
            check_positive(self.vertical_response_s, "vertical_response_s")
        check_positive(self.rewind_speed_mps, "rewind_speed_mps")
        check_positive(self.still_speed_mps, "still_speed_mps")

    @property
    def n_steps(self) -> int:
        """Number of dt steps in the horizon (samples are n_steps + 1, t = 0 included)."""
        return round(self.horizon_s / self.dt_s)

    @property
    def max_speed_mps(self) -> float:
        """Largest horizontal speed of the library [m/s]."""
        return max(max(self.speeds_mps), self.rewind_speed_mps)


@dataclass(frozen=True)
class Rollout:
    """All primitives forward-simulated from one state.

    times_s: (T,) times since the start [s], t = 0 first (T = n_steps + 1).
    positions_m: (P, T, 3) [m, world]; velocities_mps, commands_mps: (P, T, 3) [m/s].
    """

    times_s: FloatArray
    positions_m: FloatArray
    velocities_mps: FloatArray
    commands_mps: FloatArray


class PrimitiveLibrary:
    """The fixed set of P primitives and their vectorised rollout.

    Per-primitive arrays (P,): ``speeds_mps``, ``yaw_rates_radps``,
    ``climb_rates_mps``, ``heading_offsets_rad``; ``names`` (P,) strings;
    ``stop_index`` and ``rewind_index`` locate the two special rows, and
    ``is_moving`` (P,) marks the rows that are neither.
    """

    def __init__(self, config: PrimitiveLibraryConfig | None = None) -> None:
        self.config = PrimitiveLibraryConfig() if config is None else config
        c = self.config
        moving = np.array([s for s in c.speeds_mps if s > 0.0])
        S, W, C, H = np.meshgrid(
            moving, c.yaw_rates_radps, c.climb_rates_mps, c.heading_offsets_rad, indexing="ij"
        )
        climbs = [v for v in c.climb_rates_mps if v != 0.0] if 0.0 in c.speeds_mps else []
        n_grid, n_hover = S.size, len(climbs)
        self.speeds_mps = np.r_[S.ravel(), np.zeros(n_hover + 1), c.rewind_speed_mps]
        self.yaw_rates_radps = np.r_[W.ravel(), np.zeros(n_hover + 2)]
        self.climb_rates_mps = np.r_[C.ravel(), climbs, 0.0, 0.0]
        self.heading_offsets_rad = np.r_[H.ravel(), np.zeros(n_hover + 1), math.pi]
        self.stop_index = n_grid + n_hover
        self.rewind_index = self.stop_index + 1
        self.is_moving = np.ones(self.n_primitives, bool)
        self.is_moving[[self.stop_index, self.rewind_index]] = False
        self.names = [
            f"v{s:.1f}_w{w:+.1f}_c{cl:+.1f}_h{h:+.2f}"
            for s, w, cl, h in zip(S.ravel(), W.ravel(), C.ravel(), H.ravel(), strict=True)
        ]
        self.names += [f"hover_c{cl:+.1f}" for cl in climbs] + ["stop", "rewind"]
        # Closed-form first-order filter over the zero-order-held setpoints, per axis.
        n = c.n_steps
        self.times_s = np.arange(n + 1) * c.dt_s
        tau_z = c.response_s if c.vertical_response_s is None else c.vertical_response_s
        taus = np.array([c.response_s, c.response_s, tau_z])  # (3,) x, y, z
        a = np.exp(-c.dt_s / taus)  # (3,)
        k, j = np.arange(n + 1)[:, None, None], np.arange(n)[None, :, None]
        self._decay = a ** np.arange(n + 1)[:, None]  # (T, 3)
        self._filter = np.where(
            j < k, (1.0 - a) * a ** np.maximum(k - 1 - j, 0), 0.0
        )  # (T, T-1, 3)
        self._lag_m = taus * (1.0 - a)  # (3,) τ(1 − a) [s]

    @property
    def n_primitives(self) -> int:
        """P, the number of primitives."""
        return len(self.speeds_mps)

    def commands(self, velocity_mps: ArrayLike, base_heading_rad: float) -> FloatArray:
        """(P, T, 3) velocity setpoints [m/s, world] for a robot moving at
        ``velocity_mps`` (3,) with the library's base heading ``base_heading_rad``."""
        v0 = as_float_array(velocity_mps, "velocity_mps", ndim=1, last_dim=3)
        base = float(base_heading_rad)
        if not math.isfinite(base):
            raise ValueError(f"base_heading_rad: must be finite, got {base_heading_rad!r}")
        psi = (
            base + self.heading_offsets_rad[:, None] + self.yaw_rates_radps[:, None] * self.times_s
        )
        U = np.empty((self.n_primitives, len(self.times_s), 3))
        U[..., 0] = self.speeds_mps[:, None] * np.cos(psi)
        U[..., 1] = self.speeds_mps[:, None] * np.sin(psi)
        U[..., 2] = self.climb_rates_mps[:, None]
        speed = float(np.linalg.norm(v0))
        if speed >= self.config.still_speed_mps:  # rewind: back along the current velocity
            U[self.rewind_index] = -self.config.rewind_speed_mps * v0 / speed
        return U

    def rollout(
        self, position_m: ArrayLike, velocity_mps: ArrayLike, base_heading_rad: float
    ) -> Rollout:
        """Forward-simulate every primitive from ``position_m`` (3,) [m] and
        ``velocity_mps`` (3,) [m/s] (world ENU) with the first-order velocity model."""
        p0 = as_float_array(position_m, "position_m", ndim=1, last_dim=3)
        v0 = as_float_array(velocity_mps, "velocity_mps", ndim=1, last_dim=3)
        U = self.commands(v0, base_heading_rad)
        V = self._decay[None] * v0 + np.einsum("kjc,pjc->pkc", self._filter, U[:, :-1])
        steps = U[:, :-1] * self.config.dt_s + (V[:, :-1] - U[:, :-1]) * self._lag_m
        X = np.empty_like(V)
        X[:, 0] = p0
        np.cumsum(steps, axis=1, out=X[:, 1:])
        X[:, 1:] += p0
        return Rollout(self.times_s.copy(), X, V, U)

    def __repr__(self) -> str:
        c = self.config
        return (
            f"PrimitiveLibrary(P={self.n_primitives}, horizon={c.horizon_s} s, dt={c.dt_s} s, "
            f"τ={c.response_s} s)"
        )
