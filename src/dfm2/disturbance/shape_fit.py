"""The shape search behind :meth:`VoxelKernelField.fit <dfm2.disturbance.VoxelKernelField.fit>`.

For fixed ℓ the model f(x) = A φ_ker(x) + b is linear in w = [A, b], so the shape is
found by variable projection over θ = log ℓ (:class:`~.posterior.IntensityProfile`).
The best point of a small log-spaced grid (all candidates in one batched evaluation)
starts ``scipy.optimize.leastsq`` (MINPACK Levenberg–Marquardt) on the residual vector
of the linear solve, with its exact Jacobian. Sample–voxel offsets are computed once
(:class:`~.kernel.KernelPairs`), so an iteration costs one exp per pair. Should the
unconstrained optimum lie outside ``length_scale_bounds_m`` (which keep ℓ physical
with few samples), bounded SLSQP from there finishes the search.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import leastsq, minimize

from dfm2.disturbance.config import KernelFieldConfig
from dfm2.disturbance.kernel import KernelPairs
from dfm2.disturbance.posterior import IntensityProfile

FloatArray = NDArray[np.float64]


def fit_shape(
    C: FloatArray, X: FloatArray, d: FloatArray, cfg: KernelFieldConfig
) -> tuple[tuple[float, float], FloatArray]:
    """(ℓxy, ℓz) [m] minimising the VarPro cost, and φ_ker (N,) at X for that shape.

    C: (V, 3) voxel centres, X: (N, 3) sample positions [m, world], d: (N,) signal at
    X, all validated (N ≥ 4, d not constant); cfg: bounds, cut-off, prior and grid.
    """
    lo, hi = (float(np.log(v)) for v in cfg.length_scale_bounds_m)
    pairs = KernelPairs(X, C, cfg.length_scale_bounds_m[1], cfg.cutoff_sigmas)
    profile = IntensityProfile(d, cfg.prior_precision, cfg.prior_mean)
    # Start from the best point of a small log-spaced grid, evaluated in one batch.
    starts = _start_grid(lo, hi, cfg.init_grid)
    start = starts[np.argmin(profile.cost(pairs.phi(starts)))]
    reach_lo, reach_hi = lo - 20.0, hi + 20.0  # beyond: flat to round-off, exp overflows
    cache: dict[bytes, tuple[FloatArray, FloatArray]] = {}

    def residual(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Scaled ρ (N + 2,) and ∂ρ/∂θ (2, N + 2) at θ = log ℓ, cached for one θ
        (leastsq asks for both at each accepted point)."""
        key = theta.tobytes()
        if key not in cache:
            cache.clear()
            t_xy, t_z = theta.tolist()
            wild = not (reach_lo <= t_xy <= reach_hi and reach_lo <= t_z <= reach_hi)
            inside = np.clip(theta, reach_lo, reach_hi) if wild else theta
            pairs.phi_and_grad(inside, out=profile.features)
            rho, jac_t = profile.residual()
            if wild:  # a wild trial step: no slope where θ was clipped
                jac_t[inside != theta] = 0.0
            cache[key] = (rho, jac_t)
        return cache[key]

    # Levenberg–Marquardt on ρ with its exact Jacobian (∂ρ/∂θ as rows: col_deriv);
    # the first step stays within ‖θ0‖ log units of the start (diag = 1, factor = 1).
    lm = {"col_deriv": True, "xtol": 1e-4, "factor": 1.0, "diag": (1.0, 1.0)}
    # full_output: an evaluation budget hit (maxfev) returns the best point so far
    # without a RuntimeWarning on the user's terminal; the bound check below follows
    theta = leastsq(
        lambda t: residual(t)[0], start, Dfun=lambda t: residual(t)[1], full_output=True, **lm
    )[0]
    if not np.all((theta >= lo) & (theta <= hi)):
        # The unconstrained optimum lies beyond a bound (or is flat out there, as
        # with ℓz when every sample sits at one height): search the box instead.
        def cost(t: FloatArray) -> tuple[float, FloatArray]:
            rho, jac_t = residual(t)
            return float(rho @ rho), 2.0 * (jac_t @ rho)

        x0 = np.clip(theta, lo, hi) if np.all(np.isfinite(theta)) else start
        res = minimize(
            cost, x0, jac=True, method="SLSQP", bounds=[(lo, hi)] * 2, options={"ftol": 1e-8}
        )
        theta = np.clip(res.x, lo, hi) if np.all(np.isfinite(res.x)) else start
    ls_min, ls_max = cfg.length_scale_bounds_m  # exp(log(bound)) may round past it
    ls = tuple(min(max(float(v), ls_min), ls_max) for v in np.exp(theta))
    return (ls[0], ls[1]), pairs.phi(np.log(ls))[0]


@lru_cache(maxsize=8)
def _start_grid(lo: float, hi: float, n: int) -> FloatArray:
    """(n², 2) log-spaced starting shapes over the inner 80 % of [lo, hi] [log m]
    (cached, read-only)."""
    axis = np.linspace(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), n)
    grid = np.column_stack([np.repeat(axis, n), np.tile(axis, n)])
    grid.flags.writeable = False
    return grid
