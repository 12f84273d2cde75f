"""What a field is fitted to: ν itself, or the largest ν of the next commitment.

The shared planner re-plans from the robot's observed state every ``commit_s``
(1 s), so ν = ‖x_obs − x_plan(t)‖ is a saw-tooth. It restarts from 0 at every
switch, even in the middle of a fan's jet, and it peaks *after* the push: the
error accumulates while the robot keeps flying, so the largest ν appears ≈ 1 m
downstream of what caused it. The forward peak-hold target replaces each sample
by the largest ν within the following ``window_s`` — the tracking error that flying
through this place leads to within one commitment, in the same unit (m), which is
also what the planner must weigh when it considers a primitive through here.

Measured (the two-fan test aisle and generated warehouse trials): raw ν placed the
disturbance downstream of generated-warehouse fans so far that A came out ≤ 0;
the forward peak-hold puts it on the fan (``fit_target="nu"`` keeps raw ν).

Targets are registered by name (:data:`FIT_TARGETS`, :func:`register_fit_target`):
a :class:`FitTarget` turns an event's (t, ν) history into the fit's target
(:meth:`FitTarget.batch`) and streams online samples the same way
(:meth:`FitTarget.stream`, an object with ``push(t_s, x_m, nu) -> [(x, target)]``).
``AgentConfig.fit_target`` names one; its factory gets the agent's config.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2.agent.registry import Registry

FloatArray = NDArray[np.float64]


def peak_hold(t_s: ArrayLike, nu: ArrayLike, window_s: float) -> FloatArray:
    """(N,) max of ν over the samples with t_i ≤ t_j ≤ t_i + window_s.

    t_s (N,) increasing [s], ν (N,). Vectorised: window ends by ``searchsorted``,
    maxima by ``np.maximum.reduceat`` over interleaved bounds (no Python loop).
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    v = np.asarray(nu, dtype=float).reshape(-1)
    if t.shape != v.shape:
        raise ValueError(f"nu: expected {t.shape} like t_s, got {v.shape}")
    if len(t) == 0:
        return v.copy()
    lo = np.arange(len(t))
    hi = np.searchsorted(t, t + float(window_s) + 1e-9, side="right")  # exclusive, > lo
    bounds = np.stack([lo, hi], axis=1).reshape(-1)
    ext = np.append(v, -np.inf)  # so a bound equal to len(v) is valid
    return np.maximum.reduceat(ext, bounds)[::2]


class PeakHoldStream:
    """Streaming :func:`peak_hold`: a sample is released with the max of ν over its
    window once ``window_s`` of later samples exist."""

    def __init__(self, window_s: float) -> None:
        self.window_s = float(window_s)
        self._buf: deque[tuple[float, FloatArray, float]] = deque()

    def push(self, t_s: float, x_m: ArrayLike, nu: float) -> list[tuple[FloatArray, float]]:
        """Add one sample; returns the (x, peak-held ν) samples that became final."""
        self._buf.append((float(t_s), np.asarray(x_m, dtype=float).copy(), float(nu)))
        out = []
        while self._buf and t_s - self._buf[0][0] >= self.window_s - 1e-9:
            tc, xc, _ = self._buf[0]
            peak = max(v for tj, _, v in self._buf if tj <= tc + self.window_s + 1e-9)
            out.append((xc, peak))
            self._buf.popleft()
        return out


class TargetStream(Protocol):
    """Online counterpart of a target: samples in, final (x, target) samples out."""

    def push(self, t_s: float, x_m: ArrayLike, nu: float) -> list[tuple[FloatArray, float]]:
        """Add one sample; returns the samples whose target is final."""
        ...


class FitTarget(Protocol):
    """What a field is fitted to (module docstring)."""

    def batch(self, t_s: FloatArray, nu: FloatArray) -> FloatArray:
        """(N,) targets of the (N,) history t_s [s] (increasing), ν."""
        ...

    def stream(self) -> TargetStream:
        """A fresh online stream (one per mission)."""
        ...


class _RawStream:
    def push(self, t_s: float, x_m: ArrayLike, nu: float) -> list[tuple[FloatArray, float]]:
        return [(np.asarray(x_m, dtype=float), nu)]


class RawTarget:
    """``"nu"``: ν itself."""

    def __init__(self, config: Any = None) -> None:
        self.config = config

    def batch(self, t_s: FloatArray, nu: FloatArray) -> FloatArray:
        return nu

    def stream(self) -> TargetStream:
        return _RawStream()


class PeakTarget:
    """``"peak"``: the largest ν within the next ``config.fit.peak_window_s``."""

    def __init__(self, config: Any) -> None:
        self.window_s = float(config.fit.peak_window_s)

    def batch(self, t_s: FloatArray, nu: FloatArray) -> FloatArray:
        return peak_hold(t_s, nu, self.window_s)

    def stream(self) -> TargetStream:
        return PeakHoldStream(self.window_s)


FitTargetFactory = Callable[[Any], FitTarget]
FIT_TARGETS: Registry[FitTargetFactory] = Registry(
    "fit_target", {"peak": PeakTarget, "nu": RawTarget}, kind="fit target"
)


def register_fit_target(name: str, factory: FitTargetFactory, *, overwrite: bool = False) -> None:
    """Make ``factory(config)`` the fit target called ``name`` (``AgentConfig.fit_target``)."""
    FIT_TARGETS.add(name, factory, overwrite=overwrite)


def make_fit_target(name: str, config: Any, where: str = "fit_target") -> FitTarget:
    """The registered target ``name`` built for ``config``; unknown names list the known."""
    return FIT_TARGETS.lookup(name, where)(config)
