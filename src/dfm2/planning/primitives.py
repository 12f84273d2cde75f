"""The motion-primitive library and its batched rollout.

A primitive is a velocity setpoint sequence u(t) [m/s, world ENU]: a constant
horizontal speed ``s`` along a heading that starts at ``base + offset`` and turns
at the yaw rate ``ω``, plus a constant climb rate ``c``:

    u(t) = s·[cos ψ(t), sin ψ(t), 0] + [0, 0, c],    ψ(t) = ψ_base + offset + ω·t.

The robot's velocity loop is modelled per axis by a unit step response
(:mod:`dfm2.planning.response`): by default the one measured on the simulated
quadrotor horizontally (``horizontal_step_response``; dead time, overshoot) and first
order with τ = ``vertical_response_s`` vertically; first order with ``response_s``
where no table is given. The setpoint is held over each step dt (zero-order hold)
and the response is superposed over its changes:

    v_k = v_free(t_k) + Σ_{j<k} Δu_j s(t_k − t_j),
    x_k = x_0 + x_free(t_k) + Σ_{j<k} Δu_j S(t_k − t_j),

Δu_0 = u_0 − (the command now in effect), Δu_j = u_j − u_{j−1}. The free response
(v_free, x_free) is what the commands already sent still do (``history``, a
:class:`~dfm2.planning.response.CommandHistory`; without one the robot is taken to be
steady at its current velocity). So a primitive whose setpoint equals a steady
velocity travels exactly u·t; for first order the rollout is the exact solution of
v̇ = (u − v)/τ from the current velocity.

The rollout is closed form: lower-triangular (T, T−1) matrices of s and S applied to
the (P, T−1) setpoint changes of all primitives by one batched matmul per axis
group, so there is no Python loop over primitives or time steps.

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
from dfm2.planning.response import QUADX_HORIZONTAL, CommandHistory, StepResponse

FloatArray = NDArray[np.float64]

__all__ = ["PrimitiveLibrary", "PrimitiveLibraryConfig", "Rollout"]

_QUARTER = math.pi / 4
_AXIS_GROUPS = (slice(0, 2), slice(2, 3))  # horizontal x, y share one response; z its own


@dataclass(frozen=True)
class PrimitiveLibraryConfig:
    """Settings of :class:`PrimitiveLibrary`.

    horizon_s, dt_s: rollout length and sample spacing [s] (horizon a multiple of dt).
    speeds_mps: horizontal speeds [m/s] (≥ 0; 0 adds hover-and-climb rows).
    yaw_rates_radps: heading turn rates [rad/s].
    climb_rates_mps: vertical speeds [m/s] (+ up).
    heading_offsets_rad: initial heading relative to the base heading [rad] (the
        planner uses the reference path's direction as base).
    response_s: first-order time constant τ [s] of the horizontal velocity loop, used
        when ``horizontal_step_response`` is None.
    horizontal_step_response: measured :class:`StepResponse` of the horizontal loop
        (default: PyFlyt's QuadX as dfm2 simulates it; identify your robot's with
        ``StepResponse.from_step_test``). The first-order τ = 0.5 s it replaced put
        the plan up to 0.27 m ahead of a drone starting from hover (docs/planning.md).
    vertical_response_s: τ of the vertical loop [s] (None: ``response_s``). PyFlyt's
        QuadX reaches a commanded climb rate within ~0.05 s (measured); with one
        τ = 0.5 s for both, every climb ran 0.25 m ahead of its plan.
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
    horizontal_step_response: StepResponse | None = QUADX_HORIZONTAL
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
        h = self.horizontal_step_response
        if h is not None and not isinstance(h, StepResponse):
            raise ValueError(
                f"horizontal_step_response: expected a StepResponse or None, got {type(h).__name__}"
            )
        if self.vertical_response_s is not None:
            check_positive(self.vertical_response_s, "vertical_response_s")
        check_positive(self.rewind_speed_mps, "rewind_speed_mps")
        check_positive(self.still_speed_mps, "still_speed_mps")

    @property
    def n_steps(self) -> int:
        """Number of dt steps in the horizon (samples are n_steps + 1, t = 0 included)."""
        return round(self.horizon_s / self.dt_s)

    def responses(self) -> tuple[StepResponse, StepResponse]:
        """(horizontal, vertical) step responses of the modelled velocity loop."""
        h = self.horizontal_step_response or StepResponse.first_order(self.response_s)
        tau_z = self.response_s if self.vertical_response_s is None else self.vertical_response_s
        return h, StepResponse.first_order(tau_z)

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
        # Superposition matrices s(t_k − t_j), S(t_k − t_j) for j < k, per axis group.
        n = c.n_steps
        self.times_s = np.arange(n + 1) * c.dt_s
        self.responses = c.responses()
        lag = self.times_s[:, None] - self.times_s[None, :-1]  # (T, T-1)
        self._velocity_gain = [np.where(lag > 0, r.velocity(lag), 0.0) for r in self.responses]
        self._distance_gain = [np.where(lag > 0, r.distance(lag), 0.0) for r in self.responses]

    def new_history(self) -> CommandHistory:
        """A :class:`CommandHistory` long enough for this library's slowest response."""
        return CommandHistory(max(r.settle_s for r in self.responses))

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

    def free_response(
        self, velocity_mps: ArrayLike, history: CommandHistory | None = None, t_s: float = 0.0
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(v_free (T, 3) [m/s], x_free (T, 3) [m], the command now in effect (3,)): where
        the commands already sent (``history`` at ``t_s``) take the robot over the horizon
        if the setpoint stays as it is, from its measured ``velocity_mps`` (3,)."""
        v0 = as_float_array(velocity_mps, "velocity_mps", ndim=1, last_dim=3)
        ages, changes, settled = history.steps(t_s) if history is not None else (None, None, None)
        t = self.times_s
        if settled is None:  # no history: steady at the current velocity
            return np.tile(v0, (len(t), 1)), t[:, None] * v0, v0.copy()
        v_free = np.empty((len(t), 3))
        x_free = np.empty((len(t), 3))
        for g, axes in enumerate(_AXIS_GROUPS):
            resp = self.responses[g]
            s_t = self._velocity_gain[g][:, 0]  # column 0 (lag t_k − t_0): s(t), S(t)
            S_t = self._distance_gain[g][:, 0]
            later = ages[None, :] + t[:, None]  # (T, H)
            v = settled[axes] + resp.velocity(later) @ changes[:, axes]
            x = (
                t[:, None] * settled[axes]
                + (resp.distance(later) - resp.distance(ages)[None]) @ changes[:, axes]
            )
            error = v0[axes] - v[0]  # measured − predicted now: decays as the loop acts
            v_free[:, axes] = v + error * (1.0 - s_t)[:, None]
            x_free[:, axes] = x + error * (t - S_t)[:, None]
        return v_free, x_free, settled + changes.sum(axis=0)

    def rollout(
        self,
        position_m: ArrayLike,
        velocity_mps: ArrayLike,
        base_heading_rad: float,
        history: CommandHistory | None = None,
        t_s: float = 0.0,
    ) -> Rollout:
        """Forward-simulate every primitive from ``position_m`` (3,) [m] and
        ``velocity_mps`` (3,) [m/s] (world ENU) with the step-response model, the
        commands already sent taken from ``history`` at ``t_s`` (module doc)."""
        p0 = as_float_array(position_m, "position_m", ndim=1, last_dim=3)
        v_free, x_free, current = self.free_response(velocity_mps, history, t_s)
        U = self.commands(velocity_mps, base_heading_rad)
        dU = np.empty_like(U[:, :-1])
        dU[:, 0] = U[:, 0] - current
        np.subtract(U[:, 1:-1], U[:, :-2], out=dU[:, 1:])
        V = np.empty_like(U)
        X = np.empty_like(U)
        for g, axes in enumerate(_AXIS_GROUPS):
            np.matmul(self._velocity_gain[g], dU[..., axes], out=V[..., axes])
            np.matmul(self._distance_gain[g], dU[..., axes], out=X[..., axes])
        V += v_free
        X += p0 + x_free
        return Rollout(self.times_s.copy(), X, V, U)

    def __repr__(self) -> str:
        c = self.config
        return (
            f"PrimitiveLibrary(P={self.n_primitives}, horizon={c.horizon_s} s, dt={c.dt_s} s, "
            f"response={'measured' if c.horizontal_step_response else f'τ {c.response_s} s'})"
        )
