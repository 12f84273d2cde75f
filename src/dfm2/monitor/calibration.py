"""Threshold θ from a nominal calibration run (paper §III-A).

The robot first runs a path in an anomaly-free space; the signal samples ν
recorded there characterise the noise floor.  :func:`calibrate` turns them into
the detection threshold θ with a robust rule::

    med   = median(ν)
    σ_MAD = 1.4826 · median(|ν − med|)
    s     = σ_MAD if σ_MAD > 10⁻⁹·|med| else std(ν)
    θ     = max(med + k·s,  Q_q(ν) + m·s,  θ_min)

with ``k = k_mad`` (default 6), ``q = quantile`` (default 0.99, NumPy's linear
interpolation) and ``m = margin_sigma`` (default 1).  1.4826·MAD estimates the
standard deviation of Gaussian noise, so the first term is "median + 6σ" but a
few large spikes in the calibration run barely move it.  The quantile term is
a floor for skewed or heavy-tailed noise (a norm such as the tracking error is
skewed): θ always sits at least ``m`` robust σ above the q-quantile of what the
nominal run produced.  It is itself robust to spikes that are fewer than
(1 − q)·N samples; more outliers than that mean the calibration run was not
nominal.  The margin is in units of s so the config stays unit-free across
signals.  θ_min (``min_threshold``, signal units, default 0) is the smallest
deviation that counts as adversity at all: a simulator without sensor noise
calibrates θ to its numerical floor (millimetres for the simulated drone), and
then every centimetre of a turn would open an event.  The std fallback for s
handles quantised signals where more than half of the samples are identical
(MAD = 0, or a few ulps of float jitter around the median).  A run whose values
all agree to 10⁻⁹ of their magnitude (``dfm2._checks.is_constant``, whatever the
signal's unit) is constant, and calibration is refused: rounding, not noise, would
set θ.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from dfm2._checks import as_float_array, check_positive, is_constant, is_negligible

MAD_TO_SIGMA = 1.4826
"""Scale factor making the MAD a consistent estimator of a Gaussian σ."""


@dataclass(frozen=True)
class CalibrationConfig:
    """Parameters of the threshold rule (see module docstring).

    Attributes
    ----------
    k_mad: number of robust σ above the median (> 0).
    quantile: q in (0, 1] of the quantile floor.
    margin_sigma: m ≥ 0, robust σ added to the q-quantile.
    min_samples: fewest calibration samples accepted (≥ 2).
    min_threshold: θ_min ≥ 0, a floor on θ in signal units.
    """

    k_mad: float = 6.0
    quantile: float = 0.99
    margin_sigma: float = 1.0
    min_samples: int = 20
    min_threshold: float = 0.0

    def __post_init__(self) -> None:
        check_positive(self.k_mad, "k_mad")
        check_positive(self.margin_sigma, "margin_sigma", allow_zero=True)
        check_positive(self.min_threshold, "min_threshold", allow_zero=True)
        q = float(self.quantile)
        if not (np.isfinite(q) and 0.0 < q <= 1.0):
            raise ValueError(f"quantile: must be in (0, 1], got {self.quantile!r}")
        if int(self.min_samples) != self.min_samples or self.min_samples < 2:
            raise ValueError(f"min_samples: must be an integer >= 2, got {self.min_samples!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dict."""
        return asdict(self)


@dataclass(frozen=True)
class Calibration:
    """Threshold θ and noise-floor statistics of a calibration run (signal units).

    Attributes
    ----------
    threshold: θ, the detection threshold.
    median: median of ν.
    mad_sigma: 1.4826 · median absolute deviation (robust σ, may be 0).
    quantile_value: Q_q(ν) for ``config.quantile``.
    mean, std, max: plain statistics of ν (std with ddof = 0).
    n_samples: number of calibration samples.
    config: the :class:`CalibrationConfig` that produced θ.
    """

    threshold: float
    median: float
    mad_sigma: float
    quantile_value: float
    mean: float
    std: float
    max: float
    n_samples: int
    config: CalibrationConfig = field(default_factory=CalibrationConfig)

    @property
    def scale(self) -> float:
        """s, the σ estimate used by the rule (``mad_sigma``, or ``std`` when the MAD
        is 0 or negligible next to the median)."""
        return noise_scale(self.mad_sigma, self.std, self.median)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dict, config included."""
        out: dict[str, Any] = {
            key: float(getattr(self, key))
            for key in ("threshold", "median", "mad_sigma", "quantile_value", "mean", "std", "max")
        }
        out["n_samples"] = int(self.n_samples)
        out["config"] = self.config.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Calibration:
        """Inverse of :meth:`to_dict`; raises ``ValueError`` naming a missing key."""
        if not isinstance(data, dict):
            raise ValueError(f"data: expected a dict, got {type(data).__name__}")
        keys = ("threshold", "median", "mad_sigma", "quantile_value", "mean", "std", "max")
        missing = [k for k in (*keys, "n_samples") if k not in data]
        if missing:
            raise ValueError(f"data: missing key(s) {missing}")
        values = {k: float(data[k]) for k in keys}
        config = CalibrationConfig(**data.get("config", {}))
        return cls(**values, n_samples=int(data["n_samples"]), config=config)


def noise_scale(mad_sigma: float, std: float, median: float) -> float:
    """s of the threshold rule (signal units): ``mad_sigma`` unless it is at most
    10⁻⁹·|median| (a quantised signal, or float jitter), then ``std``."""
    return std if is_negligible(mad_sigma, median) else mad_sigma


def calibrate(nu_samples: ArrayLike, config: CalibrationConfig | None = None) -> Calibration:
    """Threshold θ from the signal samples (N,) of a nominal calibration run.

    Raises ``ValueError`` naming ``nu_samples`` if it is not 1-D, has fewer than
    ``config.min_samples`` values, contains NaN/inf, or is constant (its values agree
    to 10⁻⁹ of their magnitude: ``dfm2._checks.is_constant``).
    """
    cfg = CalibrationConfig() if config is None else config
    nu = as_float_array(nu_samples, "nu_samples", ndim=1)
    if nu.shape[0] < cfg.min_samples:
        raise ValueError(
            f"nu_samples: needs at least {cfg.min_samples} samples (min_samples), got {nu.shape[0]}"
        )
    median = float(np.median(nu))
    if is_constant(nu):
        raise ValueError(
            f"nu_samples: constant calibration signal (all {nu.shape[0]} values equal "
            f"{median!r} to within 1e-9 of their magnitude); cannot estimate a noise floor"
        )
    mad_sigma = MAD_TO_SIGMA * float(np.median(np.abs(nu - median)))
    std = _std(nu)
    scale = noise_scale(mad_sigma, std, median)
    quantile_value = float(np.quantile(nu, cfg.quantile))
    threshold = max(
        median + cfg.k_mad * scale, quantile_value + cfg.margin_sigma * scale, cfg.min_threshold
    )
    return Calibration(
        threshold=float(threshold),
        median=median,
        mad_sigma=mad_sigma,
        quantile_value=quantile_value,
        mean=float(np.mean(nu)),
        std=std,
        max=float(np.max(nu)),
        n_samples=int(nu.shape[0]),
        config=cfg,
    )


def _std(nu: np.ndarray) -> float:
    """std(ν) (ddof = 0) for a non-constant ν of any magnitude: squares overflow
    beyond |ν| ~ 1e154 and lose digits below ~1e-154, so such a signal is divided
    by its largest magnitude first (in between, NumPy's own value)."""
    top = float(np.max(np.abs(nu)))
    if 1e-150 <= top <= 1e150:
        return float(np.std(nu))
    return top * float(np.std(nu / top))
