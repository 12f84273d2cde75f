"""Bayesian linear regression of the intensity w = [A, b] on φ(x) = [φ_ker(x), 1].

Conjugate prior w ~ N(m0, σ_n² Λ0⁻¹) with diagonal Λ0, and a scaled-inverse-χ²
prior (ν0, s0²) on σ_n² (see :mod:`dfm2.disturbance.kernel_field` for why):

    P = ΦᵀΦ + Λ0,   m = P⁻¹(Φᵀd + Λ0 m0),   Σ_w = σ_n² P⁻¹,
    σ_n² = (ν0 s0² + ‖d − Φm‖² + (m − m0)ᵀΛ0(m − m0)) / (ν0 + max(N − 2, 0)),

floored at 10⁻¹² s0² (reached only with ν0 = 0 and a perfect fit).

Everything depends on the data only through (ΦᵀΦ, Φᵀd, Σd², N), which
:meth:`IntensityPosterior.add` accumulates: an exact recursive update.

:class:`IntensityProfile` is the same regression seen from the shape fit (variable
projection): for a template φ_ker, the penalised residual of the optimal m, as a
cost per candidate template or as a residual vector with its exact Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

NOISE_VAR_FLOOR_REL = 1e-12
"""σ_n² is at least this fraction of the prior guess s0² (signal units²)."""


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
        # a floor against σ_n² = 0 (ν0 = 0 and a perfect fit), in the prior's unit so
        # that a signal and its prior rescaled together give rescaled variances
        noise_var = max(noise_var, NOISE_VAR_FLOOR_REL * prior_noise_var)
        return mean, noise_var * precision_inv, noise_var


class IntensityProfile:
    """Variable projection of the intensity regression for the shape fit.

    For a template φ (N,) the optimal w = [A, b] = P⁻¹(Φᵀd + Λ0 m0) leaves the augmented
    residual ρ = [d − Φw, √Λ0 (m0 − w)] (N + 2,), whose squared norm is the cost. Both
    are divided by √Σ(d − d̄)², so a cost of 1 is no better than a constant whatever
    the signal's unit. d: (N,) observations; prior as in :meth:`IntensityPosterior.solve`.
    """

    def __init__(
        self, d: FloatArray, prior_precision: tuple[float, float], prior_mean: tuple[float, float]
    ) -> None:
        self.d = d
        self._prior = tuple(float(v) for v in (*prior_precision, *prior_mean))
        self.n, self.sum_d = float(len(d)), float(d.sum())
        self.unit = 1.0 / np.sqrt(float(((d - d.mean()) ** 2).sum()))
        # Rows [d, 1, φ, ∂φ/∂θ1, ∂φ/∂θ2] over the N samples, the last three written
        # through ``features``; two more columns hold the prior rows, so that one
        # product of these rows with coefficients gives ρ and its Jacobian.
        n, (la, lb), (ma, mb) = len(d), np.sqrt(self._prior[:2]), self._prior[2:]
        self._rows = np.zeros((5, n + 2))
        self._rows[0, :n], self._rows[1, :n] = d, 1.0
        self._rows[:3, n:] = [[la * ma, lb * mb], [0.0, lb], [la, 0.0]]
        self.features = self._rows[2:, :n]

    def cost(self, phi: FloatArray) -> FloatArray:
        """Scaled cost ‖ρ‖² (G,) of G candidate templates phi (G, N)."""
        la, lb, ma, mb = self._prior
        p00, p01 = np.einsum("gn,gn->g", phi, phi) + la, phi.sum(axis=1)
        a, b = solve_sym2(p00, p01, self.n + lb, phi @ self.d + la * ma, self.sum_d + lb * mb)
        r = self.d - a[:, None] * phi - b[:, None]
        return (
            np.einsum("gn,gn->g", r, r) + la * (a - ma) ** 2 + lb * (b - mb) ** 2
        ) * self.unit**2

    def residual(self) -> tuple[FloatArray, FloatArray]:
        """Scaled ρ (N + 2,) and its transposed Jacobian (2, N + 2) in the shape
        parameters θ, for the (3, N) [φ, ∂φ/∂θ1, ∂φ/∂θ2] last written to ``features``.

        With G = ∂φ/∂θ (2, N): ∂w/∂θ_i = P⁻¹([G_iᵀρ_d, 0] − A [φᵀG_i, ΣG_i]) and
        ∂ρ/∂θ_i = −[A G_i + Φ ∂w/∂θ_i, √Λ0 ∂w/∂θ_i] (exact, by the normal equations).
        """
        la, lb, ma, mb = self._prior
        n = len(self.d)
        # Rows φ, G1, G2 against columns d, 1, φ: every inner product needed below.
        (pd, p1, pp), (g1d, g11, g1p), (g2d, g21, g2p) = (
            self.features @ self._rows[:3, :n].T
        ).tolist()
        p00, p11 = pp + la, self.n + lb
        a, b = solve_sym2(p00, p1, p11, pd + la * ma, self.sum_d + lb * mb)
        # G_iᵀρ_d − A φᵀG_i = G_iᵀd − 2A φᵀG_i − b ΣG_i
        da1, db1 = solve_sym2(p00, p1, p11, g1d - 2.0 * a * g1p - b * g11, -a * g11)
        da2, db2 = solve_sym2(p00, p1, p11, g2d - 2.0 * a * g2p - b * g21, -a * g21)
        u = self.unit
        coef = np.array(
            [
                [u, -u * b, -u * a, 0.0, 0.0],
                [0.0, -u * db1, -u * da1, -u * a, 0.0],
                [0.0, -u * db2, -u * da2, 0.0, -u * a],
            ]
        )
        out = coef @ self._rows  # (3, N + 2): rows ρ, ∂ρ/∂θ1, ∂ρ/∂θ2
        return out[0], out[1:]
