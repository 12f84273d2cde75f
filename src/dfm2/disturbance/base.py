"""Interface of a disturbance model, the plain-data form the danger library stores,
and the error a model raises when asked for what it has not learned yet.

A disturbance model maps world positions (N, 3) [m, world frame ENU] to the
predicted value of the operational signal ν there (tracking error in metres,
covariance trace in m², or whatever signal the robot monitors), with a
predictive standard deviation in the same unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.exceptions import NotFittedError as _SklearnNotFittedError


class NotFittedError(_SklearnNotFittedError):
    """A model was asked for something it learns (a prediction, a learned attribute, a
    transfer) before ``fit``. Both a ``ValueError`` and an ``AttributeError`` (so
    ``hasattr(model, "intensity_")`` is False until it is fitted), and a
    ``sklearn.exceptions.NotFittedError``, which it subclasses."""


@runtime_checkable
class DisturbanceModel(Protocol):
    """What the planner needs from a learned disturbance: mean and std at positions."""

    def predict(
        self, X: ArrayLike, return_std: bool = False
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Predicted signal (N,) at world positions X (N, 3); with std (N,) if asked."""
        ...


@dataclass(frozen=True)
class FieldParams:
    """Everything needed to rebuild a fitted :class:`VoxelKernelField` (JSON-friendly).

    Besides the paper's parameters (ℓxy, ℓz, A, b) it keeps the Bayesian intensity
    posterior and its sufficient statistics, so a field loaded from the library can
    keep learning with ``partial_fit``.

    Attributes
    ----------
    length_scale_xy_m, length_scale_z_m: horizontal / vertical kernel spread ℓxy, ℓz [m].
    weight_mean: (2,) posterior mean of w = [A, b] (signal units).
    weight_cov: (2, 2) posterior covariance Σ_w of w.
    noise_var: aleatoric noise variance σ_n² (signal units²).
    n_samples: number of observations behind the posterior.
    gram: (2, 2) Φᵀ Φ accumulated over observations (without the prior).
    moment: (2,) Φᵀ d accumulated over observations.
    sum_sq: Σ d², accumulated over observations.
    config: the field's :class:`KernelFieldConfig` as a dict.
    """

    length_scale_xy_m: float
    length_scale_z_m: float
    weight_mean: tuple[float, float]
    weight_cov: tuple[tuple[float, float], tuple[float, float]]
    noise_var: float
    n_samples: int
    gram: tuple[tuple[float, float], tuple[float, float]]
    moment: tuple[float, float]
    sum_sq: float
    config: dict[str, Any] = field(default_factory=dict)

    @property
    def intensity(self) -> float:
        """A, the posterior mean amplitude."""
        return self.weight_mean[0]

    @property
    def offset(self) -> float:
        """b, the posterior mean baseline."""
        return self.weight_mean[1]

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dict (lists, floats, ints)."""
        return {
            "length_scale_xy_m": float(self.length_scale_xy_m),
            "length_scale_z_m": float(self.length_scale_z_m),
            "weight_mean": [float(v) for v in self.weight_mean],
            "weight_cov": [[float(v) for v in row] for row in self.weight_cov],
            "noise_var": float(self.noise_var),
            "n_samples": int(self.n_samples),
            "gram": [[float(v) for v in row] for row in self.gram],
            "moment": [float(v) for v in self.moment],
            "sum_sq": float(self.sum_sq),
            "config": dict(self.config),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FieldParams:
        """Inverse of :meth:`to_dict`; raises ``ValueError`` naming a missing/bad key."""
        required = (
            "length_scale_xy_m",
            "length_scale_z_m",
            "weight_mean",
            "weight_cov",
            "noise_var",
            "n_samples",
            "gram",
            "moment",
            "sum_sq",
        )
        if not isinstance(data, dict):
            raise ValueError(f"field params: expected a dict, got {type(data).__name__}")
        missing = [k for k in required if k not in data]
        if missing:
            raise ValueError(f"field params: missing key(s) {missing}")
        shapes = {"weight_mean": (2,), "weight_cov": (2, 2), "gram": (2, 2), "moment": (2,)}
        arrays = {}
        for key, shape in shapes.items():
            try:
                arrays[key] = np.asarray(data[key], dtype=float).reshape(shape)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"field params: {key}: expected {shape} numbers ({exc})") from None
        scalars = {}
        for key in ("length_scale_xy_m", "length_scale_z_m", "noise_var", "sum_sq"):
            v = data[key]
            if isinstance(v, bool) or not isinstance(v, int | float | np.number):
                raise ValueError(f"field params: {key}: expected a number, got {v!r}")
            scalars[key] = float(v)
        for key, value in [*arrays.items(), *scalars.items()]:
            if not np.all(np.isfinite(value)):
                raise ValueError(f"field params: {key} must be finite, got {value}")
        n = data["n_samples"]
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ValueError(f"field params: n_samples: expected an integer >= 0, got {n!r}")
        config = data.get("config", {})
        if not isinstance(config, dict):
            raise ValueError(f"field params: config: expected a dict, got {config!r}")
        mean, cov, gram, moment = (arrays[k] for k in shapes)
        params = cls(
            length_scale_xy_m=scalars["length_scale_xy_m"],
            length_scale_z_m=scalars["length_scale_z_m"],
            weight_mean=(float(mean[0]), float(mean[1])),
            weight_cov=((cov[0, 0], cov[0, 1]), (cov[1, 0], cov[1, 1])),
            noise_var=scalars["noise_var"],
            n_samples=int(n),
            gram=((gram[0, 0], gram[0, 1]), (gram[1, 0], gram[1, 1])),
            moment=(float(moment[0]), float(moment[1])),
            sum_sq=scalars["sum_sq"],
            config=dict(config),
        )
        for key in ("length_scale_xy_m", "length_scale_z_m", "noise_var"):
            value = getattr(params, key)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"field params: {key} must be finite and > 0, got {value}")
        return params
