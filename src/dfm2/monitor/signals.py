"""The paper's two operational signals ν(t) (§III-A, Eq. 1) and the signal registry.

* ``"tracking_error"`` — :class:`TrackingErrorSignal`, ν = ‖x_obs − x_ref‖ [m].
* ``"cov_trace"`` — :class:`CovarianceTraceSignal`, ν = Tr(Σ_pose) [m² (+ rad²)].

Adding your own signal
----------------------
Write a class with ``name``, ``unit``, ``inputs`` and a batch
``evaluate(**arrays) -> (N,) float64`` (see :class:`dfm2.monitor.base.Signal`),
raising ``ValueError`` that names the bad argument, and register a factory::

    from dataclasses import dataclass
    from dfm2.monitor import register_signal, make_signal

    @dataclass(frozen=True)
    class SpeedErrorSignal:
        name: str = "speed_error"
        unit: str = "m/s"
        inputs: tuple[str, ...] = ("v_obs_mps", "v_ref_mps")

        def evaluate(self, *, v_obs_mps, v_ref_mps):
            ...  # (N, 3) velocities -> (N,) speeds of the difference

    register_signal("speed_error", SpeedErrorSignal)
    signal = make_signal("speed_error")

``SIGNALS`` is a plain dict name → factory (any callable returning a
:class:`Signal`); ``register_signal`` refuses to overwrite an entry unless
``overwrite=True``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2._checks import as_float_array, as_points, check_same_length
from dfm2.monitor.base import Signal


@dataclass(frozen=True)
class TrackingErrorSignal:
    """ν = ‖x_obs − x_ref‖₂, the trajectory tracking error [m].

    Both positions are (N, 3) in the same world frame (ENU) [m]; a single (3,)
    position is promoted to (1, 3).  Stateless: the dataclass has no parameters.
    """

    @property
    def name(self) -> str:
        return "tracking_error"

    @property
    def unit(self) -> str:
        return "m"

    @property
    def inputs(self) -> tuple[str, ...]:
        return ("x_obs", "x_ref")

    def evaluate(self, *, x_obs: ArrayLike, x_ref: ArrayLike) -> NDArray[np.float64]:
        """Tracking error (N,) [m] from observed and reference positions (N, 3) [m, world]."""
        obs = as_points(x_obs, "x_obs")
        ref = as_points(x_ref, "x_ref")
        check_same_length(obs, "x_obs", ref, "x_ref")
        return np.linalg.norm(obs - ref, axis=1)


@dataclass(frozen=True)
class CovarianceTraceSignal:
    """ν = Tr(Σ_pose), the state estimator's pose uncertainty.

    Parameters
    ----------
    position_only:
        Use only the position block Σ[:3, :3] of a 6×6 pose covariance ordered
        (x, y, z, rot_x, rot_y, rot_z) as in ROS ``PoseWithCovariance``; ν is
        then in m².  Otherwise ν is the trace of the whole (k, k) matrix, which
        for a 6×6 pose mixes m² and rad².
    """

    position_only: bool = False

    @property
    def name(self) -> str:
        return "cov_trace"

    @property
    def unit(self) -> str:
        return "m²" if self.position_only else "m² + rad²"

    @property
    def inputs(self) -> tuple[str, ...]:
        return ("cov_pose",)

    def evaluate(self, *, cov_pose: ArrayLike) -> NDArray[np.float64]:
        """Trace (N,) of covariance matrices ``cov_pose`` (N, k, k); a single (k, k) is promoted.

        Raises ``ValueError`` naming ``cov_pose`` if the matrices are not square,
        contain non-finite values, have a negative variance on the diagonal, or
        (with ``position_only``) are not 6×6.
        """
        cov = as_float_array(cov_pose, "cov_pose")
        if cov.ndim == 2:
            cov = cov[None]
        if cov.ndim != 3 or cov.shape[0] < 1:
            raise ValueError(f"cov_pose: expected (N, k, k) or (k, k) array, got shape {cov.shape}")
        if cov.shape[1] != cov.shape[2] or cov.shape[1] < 1:
            raise ValueError(f"cov_pose: matrices must be square (k, k), got shape {cov.shape}")
        if self.position_only and cov.shape[1] != 6:
            raise ValueError(
                f"cov_pose: position_only needs 6×6 pose covariances, got shape {cov.shape}"
            )
        diag = np.diagonal(cov, axis1=1, axis2=2)
        if np.any(diag < 0):
            rows = np.flatnonzero(np.any(diag < 0, axis=1))
            raise ValueError(
                f"cov_pose: negative variance on the diagonal in sample(s) {rows[:5].tolist()}"
            )
        if self.position_only:
            diag = diag[:, :3]
        return diag.sum(axis=1)


SignalFactory = Callable[..., Signal]

SIGNALS: dict[str, SignalFactory] = {
    "tracking_error": TrackingErrorSignal,
    "cov_trace": CovarianceTraceSignal,
}


def register_signal(name: str, factory: SignalFactory, *, overwrite: bool = False) -> None:
    """Add ``factory`` (a callable returning a :class:`Signal`) to :data:`SIGNALS` as ``name``."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"name: must be a non-empty string, got {name!r}")
    if not callable(factory):
        raise ValueError(f"factory: must be callable, got {type(factory).__name__}")
    if name in SIGNALS and not overwrite:
        raise ValueError(f"name: signal {name!r} is already registered (pass overwrite=True)")
    SIGNALS[name] = factory


def make_signal(name: str, **params: Any) -> Signal:
    """Build the registered signal ``name`` with keyword ``params`` (e.g. ``position_only``)."""
    try:
        factory = SIGNALS[name]
    except (KeyError, TypeError):
        raise ValueError(f"name: unknown signal {name!r}; known: {sorted(SIGNALS)}") from None
    return factory(**params)
