"""How the robot's velocity loop answers its setpoints: the model behind every rollout.

A :class:`StepResponse` describes one axis: s(t) is the velocity reached t seconds
after a unit step of the setpoint (s(0) = 0, s → 1), S(t) = ∫₀ᵗ s the distance
travelled. It is either first order, s = 1 − e^{−t/τ}, or **measured**: a table of
s(k·dt) from a step test of the real robot (or the simulator), linear between
samples, 1 after the last (the test must run until the loop has settled).

For a linear velocity loop the velocity at time t after "now" is the sum of the
steps of every setpoint change, past and planned (superposition):

    v(t) = Σ_i Δc_i s(a_i + t) + (v_obs − v̂) (1 − s(t)) + Σ_j Δu_j s(t − t_j),

with Δc_i the changes of the commands already sent (a_i seconds ago; v̂ = what they
predict for now), Δu_j those of the plan's setpoints, and the middle term letting a
measured velocity error (v_obs ≠ v̂, e.g. after a gust) decay as the loop removes
it. For a first-order loop this is exactly the closed-form first-order rollout; for
a loop with dead time and overshoot (PyFlyt's QuadX: 8 % of a 1.5 m/s step after
0.2 s, 15 % overshoot at 3 s, settled after ≈ 10 s) only the full history predicts
where the robot will be. :class:`CommandHistory` keeps that history.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2._checks import as_float_array, check_positive

FloatArray = NDArray[np.float64]

__all__ = ["QUADX_HORIZONTAL", "CommandHistory", "StepResponse"]

_SETTLED_TOLERANCE = 0.05  # a measured table must end within this of 1


@dataclass(frozen=True)
class StepResponse:
    """One axis of a velocity loop's unit step response (module doc).

    tau_s: first-order time constant [s]; or
    samples: s(k·dt_s) for k = 0 … N−1 (N ≥ 2, s(0) = 0, last within 0.05 of 1).
    dt_s: spacing of ``samples`` [s].
    source: where a measured table came from (free text, kept in saved configs).
    """

    tau_s: float | None = None
    samples: tuple[float, ...] = ()
    dt_s: float = 0.05
    source: str = ""

    def __post_init__(self) -> None:
        check_positive(self.dt_s, "dt_s")
        if (self.tau_s is None) == (len(self.samples) == 0):
            raise ValueError("StepResponse: give exactly one of tau_s and samples")
        if self.tau_s is not None:
            check_positive(self.tau_s, "tau_s")
            return
        s = as_float_array(self.samples, "samples", ndim=1, min_rows=2)
        if abs(s[0]) > 1e-9:
            raise ValueError(f"samples: must start at 0 (no response at t = 0), got {s[0]}")
        if abs(s[-1] - 1.0) > _SETTLED_TOLERANCE:
            raise ValueError(
                f"samples: must end settled within {_SETTLED_TOLERANCE} of 1, got {s[-1]:.3f};"
                " run the step test longer"
            )

    @classmethod
    def first_order(cls, tau_s: float) -> StepResponse:
        """s(t) = 1 − e^{−t/τ}."""
        return cls(tau_s=float(tau_s))

    @classmethod
    def from_step_test(
        cls,
        times_s: ArrayLike,
        velocity_mps: ArrayLike,
        step_mps: float,
        dt_s: float = 0.05,
        source: str = "",
    ) -> StepResponse:
        """Identify a measured response from a logged step test on one axis.

        times_s (N,): increasing, the setpoint stepped by ``step_mps`` at t = 0;
        velocity_mps (N,): the measured velocity on that axis (the level before the
        step is taken as v(0) and removed). Resampled onto ``dt_s`` from t = 0 to
        the last time.
        """
        t = as_float_array(times_s, "times_s", ndim=1, min_rows=2)
        v = as_float_array(velocity_mps, "velocity_mps", ndim=1)
        if len(v) != len(t):
            raise ValueError(f"velocity_mps: expected {len(t)} samples like times_s, got {len(v)}")
        if np.any(np.diff(t) <= 0) or t[0] > 0:
            raise ValueError("times_s: must increase and start at or before the step (t ≤ 0)")
        step = float(step_mps)
        if not math.isfinite(step) or step == 0:
            raise ValueError(f"step_mps: must be finite and non-zero, got {step_mps!r}")
        grid = np.arange(0.0, t[-1] + 1e-9, check_positive(dt_s, "dt_s"))
        s = (np.interp(grid, t, v) - np.interp(0.0, t, v)) / step
        return cls(samples=tuple(round(float(x), 6) for x in s), dt_s=float(dt_s), source=source)

    @classmethod
    def from_json(cls, path: str | Path) -> StepResponse:
        """Load a table written by :meth:`to_json`; a clear error names a bad file."""
        try:
            data: dict[str, Any] = json.loads(Path(path).read_text())
            samples = tuple(float(x) for x in data["samples"])
            source = str(data.get("source", ""))
            return cls(samples=samples, dt_s=float(data["dt_s"]), source=source)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"step response file {path}: {exc}") from None

    def to_json(self, path: str | Path) -> None:
        """Write a measured table (``samples``, ``dt_s``, ``source``) as JSON."""
        if self.tau_s is not None:
            raise ValueError("to_json: a first-order response has no table (use tau_s)")
        Path(path).write_text(
            json.dumps({"dt_s": self.dt_s, "source": self.source, "samples": self.samples})
        )

    @property
    def settle_s(self) -> float:
        """After this long [s] s(t) = 1 (to 5e-5 for first order): older commands are settled."""
        if self.tau_s is not None:
            return 10.0 * self.tau_s
        return (len(self.samples) - 1) * self.dt_s

    def velocity(self, t_s: ArrayLike) -> FloatArray:
        """s(t) at times ``t_s`` [s] (any shape; 0 for t ≤ 0)."""
        t = np.maximum(np.asarray(t_s, dtype=float), 0.0)
        if self.tau_s is not None:
            return -np.expm1(-t / self.tau_s)
        grid, s, _ = self._table
        return np.interp(t, grid, s, right=1.0)

    def distance(self, t_s: ArrayLike) -> FloatArray:
        """S(t) = ∫₀ᵗ s [s] (distance per unit step) at times ``t_s`` (0 for t ≤ 0)."""
        t = np.maximum(np.asarray(t_s, dtype=float), 0.0)
        if self.tau_s is not None:
            return t + self.tau_s * np.expm1(-t / self.tau_s)
        _, s, area = self._table
        dt = self.dt_s
        k = np.minimum((t / dt).astype(int), len(s) - 2)
        r = np.minimum(t - k * dt, dt)  # time into sample interval k (exact integral of
        inside = area[k] + s[k] * r + 0.5 * (s[k + 1] - s[k]) * r * r / dt  # the linear s)
        return np.where(t > self.settle_s, area[-1] + (t - self.settle_s), inside)

    @cached_property
    def _table(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(sample times, s, S at the sample times) of a measured table, built once."""
        s = np.asarray(self.samples, dtype=float)
        area = np.concatenate([[0.0], np.cumsum(0.5 * (s[1:] + s[:-1]) * self.dt_s)])
        return np.arange(len(s)) * self.dt_s, s, area


def _packaged(name: str) -> StepResponse:
    return StepResponse.from_json(Path(__file__).with_name("data") / name)


#: PyFlyt QuadX (dfm2's simulated quadrotor), horizontal axis, 1.5 m/s step from hover
#: (regenerate: ``python benchmarks/identify_response.py --write``).
QUADX_HORIZONTAL = _packaged("quadx_horizontal_step.json")


class CommandHistory:
    """The velocity setpoints sent to the robot [m/s, world], for :class:`StepResponse`
    superposition. Commands older than ``memory_s`` have settled and are folded into
    one level (``settled_mps``), so the history stays bounded."""

    def __init__(self, memory_s: float) -> None:
        self.memory_s = check_positive(memory_s, "memory_s")
        self.reset()

    def reset(self, settled_mps: ArrayLike | None = None) -> None:
        """Forget the commands; the robot is taken to be steady at ``settled_mps``
        (None: at whatever velocity the first rollout observes)."""
        self.settled_mps = None if settled_mps is None else np.asarray(settled_mps, float)
        self._times: list[float] = []
        self._commands: list[FloatArray] = []

    def __len__(self) -> int:
        return len(self._times)

    def record(self, t_s: float, command_mps: ArrayLike, velocity_mps: ArrayLike) -> None:
        """The command (3,) in effect from ``t_s`` on; ``velocity_mps`` (3,) is the robot's
        velocity then (the settled level if this is the first command)."""
        if self._times and t_s < self._times[-1]:
            raise ValueError(f"t_s: went backwards ({t_s} < {self._times[-1]}); call reset()")
        if self.settled_mps is None:
            self.settled_mps = np.asarray(velocity_mps, float).copy()
        self._times.append(float(t_s))
        self._commands.append(np.asarray(command_mps, float)[:3].copy())
        while t_s - self._times[0] >= self.memory_s:  # s(age) = 1 from here on
            self.settled_mps = self._commands.pop(0)
            self._times.pop(0)

    def steps(self, t_s: float) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """(ages (H,) [s] since each command took effect at ``t_s``, their changes (H, 3)
        [m/s] over the one before, the settled level (3,); None before any command)."""
        if self.settled_mps is None:
            return np.zeros(0), np.zeros((0, 3)), None
        cmds = np.array(self._commands).reshape(-1, 3)
        before = np.vstack([self.settled_mps, cmds[:-1]])
        return t_s - np.array(self._times), cmds - before, self.settled_mps
