"""Settings of :class:`~dfm2.disturbance.VoxelKernelField` and their checks.

:class:`KernelFieldConfig` (fitting and prior settings, checked when it is made), its
plain-dict form for the danger library, and the checks of the estimator's own
constructor arguments. Following scikit-learn, the estimator's constructor only
stores its arguments; ``fit``, ``partial_fit`` and whatever else reads them call the
checks below, which raise ``ValueError`` naming the parameter.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import as_float_array, check_positive
from dfm2.disturbance.kernel import DEFAULT_CUTOFF_SIGMAS

SIGNAL_MAGNITUDE_MAX = 1e100
"""Largest |d| (and smallest non-zero max |d|: 1 / this) a field accepts, in signal
units. The shape fit is scale-free, but the posterior is kept in signal units: Σd²,
σ_n² and Σ_w are squares of the signal, which overflow (or lose their digits) for
|d| beyond ~1e±154; 1e±100 leaves room for many samples and small prior precisions."""


@dataclass(frozen=True)
class KernelFieldConfig:
    """Settings of :class:`VoxelKernelField`.

    Attributes
    ----------
    length_scale_bounds_m: (min, max) allowed for both ℓxy and ℓz [m].
    cutoff_sigmas: kernel contributions with Q_ℓ > cutoff_sigmas² are dropped
        (4 → each dropped term is below 3.4e-4 of a voxel's peak).
    prior_precision: diagonal of Λ0 for [A, b], in observations-at-φ=1 (see
        :mod:`dfm2.disturbance.kernel_field`).
    prior_mean: m0 for [A, b] (signal units).
    prior_noise_var: s0², prior guess of σ_n² (signal units²).
    prior_noise_dof: ν0, weight of that guess in pseudo-observations.
    init_grid: log-spaced starting values per length scale for the shape search.
    """

    length_scale_bounds_m: tuple[float, float] = (0.05, 5.0)
    cutoff_sigmas: float = DEFAULT_CUTOFF_SIGMAS
    prior_precision: tuple[float, float] = (1e-2, 1e-2)
    prior_mean: tuple[float, float] = (0.0, 0.0)
    prior_noise_var: float = 1e-4
    prior_noise_dof: float = 1.0
    init_grid: int = 4

    def __post_init__(self) -> None:
        lo, hi = self.length_scale_bounds_m
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
            raise ValueError(
                f"length_scale_bounds_m: need 0 < min < max, got {self.length_scale_bounds_m}"
            )
        if not (np.isfinite(self.cutoff_sigmas) and self.cutoff_sigmas > 0):
            raise ValueError(f"cutoff_sigmas: must be > 0, got {self.cutoff_sigmas}")
        # NaN fails every comparison, so each check asks for what is valid, finite first
        prec, mean = self.prior_precision, self.prior_mean
        if not (len(prec) == 2 and all(np.isfinite(p) and p > 0 for p in prec)):
            raise ValueError(f"prior_precision: need two finite values > 0, got {prec}")
        if not (len(mean) == 2 and all(np.isfinite(m) for m in mean)):
            raise ValueError(f"prior_mean: need two finite values, got {mean}")
        var, dof = self.prior_noise_var, self.prior_noise_dof
        if not (np.isfinite(var) and var > 0):
            raise ValueError(f"prior_noise_var: must be finite and > 0, got {var}")
        if not (np.isfinite(dof) and dof >= 0):
            raise ValueError(f"prior_noise_dof: must be finite and >= 0, got {dof}")
        if self.init_grid < 1:
            raise ValueError(f"init_grid: must be >= 1, got {self.init_grid}")


def config_to_dict(cfg: KernelFieldConfig) -> dict[str, Any]:
    """``cfg`` as a JSON-friendly dict (tuples as lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()}


def config_from_dict(data: dict[str, Any]) -> KernelFieldConfig:
    """Inverse of :func:`config_to_dict`; ``ValueError`` names unknown keys."""
    known = KernelFieldConfig.__dataclass_fields__
    unknown = set(data) - set(known)
    if unknown:
        raise ValueError(f"field params config: unknown key(s) {sorted(unknown)}")
    return KernelFieldConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


# ------------------------------------------------ checks of the estimator's arguments
def check_config(config: object) -> KernelFieldConfig:
    """The ``config`` argument resolved: None → the defaults."""
    if config is None:
        return KernelFieldConfig()
    if not isinstance(config, KernelFieldConfig):
        raise ValueError(f"config: expected a KernelFieldConfig or None, got {config!r}")
    return config


def check_length_scales(value: object, name: str) -> tuple[float, float] | None:
    """``None``, or (ℓxy, ℓz) [m] as two finite floats > 0."""
    if value is None:
        return None
    ls = as_float_array(value, name, ndim=1)  # type: ignore[arg-type]
    if ls.shape != (2,) or np.any(ls <= 0):
        raise ValueError(f"{name}: need (ℓxy, ℓz) > 0, got {value}")
    return (float(ls[0]), float(ls[1]))


def check_signal(value: object, name: str) -> NDArray[np.float64]:
    """(N,) finite float signal whose largest magnitude is 0 or within
    [1 / SIGNAL_MAGNITUDE_MAX, SIGNAL_MAGNITUDE_MAX]; ``ValueError`` naming it otherwise."""
    d = as_float_array(value, name, ndim=1, allow_nonfinite=True)  # type: ignore[arg-type]
    top, lo = (float(abs(d).max()) if d.size else 0.0), 1.0 / SIGNAL_MAGNITUDE_MAX
    if not math.isfinite(top):  # NaN and inf show in the max: one pass checks both
        as_float_array(d, name)  # raises, with the shared message
    if top != 0.0 and not lo <= top <= SIGNAL_MAGNITUDE_MAX:
        raise ValueError(
            f"{name}: largest magnitude {top:.3g} is outside [{lo:g}, "
            f"{SIGNAL_MAGNITUDE_MAX:g}]: the field's "
            "variances (signal units²) cannot be represented; express the signal in "
            "another unit"
        )
    return d


def check_number(value: object, name: str, *, allow_zero: bool = False) -> float:
    """``value`` as a finite float > 0 (or >= 0); ``ValueError`` naming it otherwise."""
    try:
        float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number, got {value!r}") from None
    return check_positive(value, name, allow_zero=allow_zero)  # type: ignore[arg-type]
