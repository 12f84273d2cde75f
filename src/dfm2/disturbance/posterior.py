"""Bayesian linear regression of the intensity w = [A, b] on φ(x) = [φ_ker(x), 1].

Conjugate prior w ~ N(m0, σ_n² Λ0⁻¹) with diagonal Λ0, and a scaled-inverse-χ²
prior (ν0, s0²) on σ_n² (see :mod:`dfm2.disturbance.kernel_field` for why):

    P = ΦᵀΦ + Λ0,   m = P⁻¹(Φᵀd + Λ0 m0),   Σ_w = σ_n² P⁻¹,
    σ_n² = (ν0 s0² + ‖d − Φm‖² + (m − m0)ᵀΛ0(m − m0)) / (ν0 + max(N − 2, 0)).

Everything depends on the data only through (ΦᵀΦ, Φᵀd, Σd², N), which
:meth:`IntensityPosterior.add` accumulates: an exact recursive update.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def solve_sym2(a: Any, b: Any, c: Any, r0: Any, r1: Any) -> tuple[Any, Any]:
    """Solve symmetric 2×2 systems [[a, b], [b, c]] w = [r0, r1] in closed form
    (element-wise over arrays)."""
    det = a * c - b * b
    return (c * r0 - b * r1) / det, (a * r1 - b * r0) / det


@dataclass
class IntensityPosterior:
    """Sufficient statistics of the data (the prior is applied in :meth:`solve`)."""

    gram: FloatArray = field(default_factory=lambda: np.zeros((2, 2)))  # ΦᵀΦ
    moment: FloatArray = field(default_factory=lambda: np.zeros(2))  # Φᵀd
    sum_sq: float = 0.0  # Σ d²
    n: int = 0

    def add(self, phi_ker: FloatArray, d: FloatArray) -> None:
        """Accumulate observations d (N,) taken where the template is φ_ker (N,)."""
        s1 = float(phi_ker.sum())
        self.gram[0, 0] += float(phi_ker @ phi_ker)
        self.gram[0, 1] += s1
        self.gram[1, 0] += s1
        self.gram[1, 1] += len(d)
        self.moment[0] += float(phi_ker @ d)
        self.moment[1] += float(d.sum())
        self.sum_sq += float(d @ d)
        self.n += len(d)

    def copy(self) -> IntensityPosterior:
        """An independent copy."""
        return IntensityPosterior(self.gram.copy(), self.moment.copy(), self.sum_sq, self.n)

    def solve(
        self,
        prior_precision: tuple[float, float],
        prior_mean: tuple[float, float],
        prior_noise_var: float,
        prior_noise_dof: float,
    ) -> tuple[FloatArray, FloatArray, float]:
        """Posterior mean m (2,), covariance Σ_w (2, 2) and noise variance σ_n²."""
        lam = np.diag(prior_precision)
        m0 = np.asarray(prior_mean, dtype=float)
        precision = self.gram + lam
        (a, b), (_, c) = precision
        precision_inv = np.array([[c, -b], [-b, a]]) / (a * c - b * b)
        mean = precision_inv @ (self.moment + lam @ m0)
        rss = self.sum_sq + m0 @ lam @ m0 - mean @ precision @ mean
        dof = prior_noise_dof + max(self.n - 2, 0)
        noise_var = (prior_noise_dof * prior_noise_var + max(rss, 0.0)) / max(dof, 1e-12)
        noise_var = max(noise_var, 1e-12)
        return mean, noise_var * precision_inv, noise_var
