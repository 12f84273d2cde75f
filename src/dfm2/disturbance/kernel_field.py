"""Voxel-centric anisotropic kernel field with a Bayesian intensity posterior (§IV-D).

The disturbance a robot feels at world position x [m, world frame ENU] is modelled as

    f(x) = A · φ_ker(x) + b,    φ_ker(x) = Σ_j exp(−½ Q_ℓ(x − c_j)),
    Q_ℓ(δ) = (δx² + δy²) / ℓxy² + δz² / ℓz²,

with c_j the centres of the hazard's cause voxels (paper Eqs. 3–5). One kernel shape
is shared by every voxel, so what is learned on one instance transfers to another
instance of the same class with different voxels (:meth:`VoxelKernelField.transfer`).

Fitting (:meth:`VoxelKernelField.fit`)
    For fixed ℓ the model is linear in w = [A, b], so the shape is found by variable
    projection over θ = log ℓ. The best point of a small log-spaced grid (all
    candidates in one batched evaluation) starts ``scipy.optimize.leastsq`` (MINPACK
    Levenberg–Marquardt) on the residual vector of the linear solve, with its exact
    Jacobian. Sample–voxel offsets are computed once (:class:`KernelPairs`), so an
    iteration costs one exp per pair. Should the unconstrained optimum lie outside
    ``length_scale_bounds_m`` (which keep ℓ physical with few samples), bounded SLSQP
    from there finishes the search.

Uncertainty (:attr:`VoxelKernelField.weight_cov_`)
    With the shape fixed, w has the conjugate Gaussian posterior of Bayesian linear
    regression on φ(x) = [φ_ker(x), 1] (formulas in :mod:`.posterior`), and
    σ²(x*) = σ_n² + φ(x*)ᵀ Σ_w φ(x*). The prior w ~ N(m0, σ_n² Λ0⁻¹) with a small
    diagonal Λ0 (default 0.01, one hundredth of an observation at φ = 1) is what few
    samples need: when every sample sees nearly the same φ_ker (all inside the plume,
    or none near it) A and b are not separately identifiable and the paper's
    Σ_w = σ_n²(ΦᵀΦ)⁻¹ does not exist. The weak prior keeps the posterior proper,
    shrinks nothing measurably once data exist, and leaves std(A) large (≈ 10 σ_n
    per unit φ) where the template predicts disturbance but no data were taken — the
    behaviour §IV-D asks for. ν0, s0² (a weak scaled-inverse-χ² prior) define σ_n²
    from the first sample on. The posterior depends on the data only through
    (ΦᵀΦ, Φᵀd, Σd², N), so :meth:`VoxelKernelField.partial_fit` is an exact
    recursive update: streaming samples gives the batch posterior.

Cut-off
    Kernel contributions with Q_ℓ > cutoff_sigmas² are dropped everywhere (fit and
    predict alike, so both see the same model). Prediction finds the voxels within
    the cut-off through a ``scipy.spatial.cKDTree`` built in the anisotropically
    scaled space where Q_ℓ is a Euclidean distance, so queries far from a hazard
    cost almost nothing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import leastsq, minimize

from dfm2._checks import as_float_array, as_points, check_positive, check_same_length
from dfm2.disturbance.base import FieldParams
from dfm2.disturbance.kernel import DEFAULT_CUTOFF_SIGMAS, KernelPairs, KernelTemplate
from dfm2.disturbance.posterior import IntensityPosterior, IntensityProfile

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class KernelFieldConfig:
    """Settings of :class:`VoxelKernelField`.

    Attributes
    ----------
    length_scale_bounds_m: (min, max) allowed for both ℓxy and ℓz [m].
    cutoff_sigmas: kernel contributions with Q_ℓ > cutoff_sigmas² are dropped
        (4 → each dropped term is below 3.4e-4 of a voxel's peak).
    prior_precision: diagonal of Λ0 for [A, b], in observations-at-φ=1 (see module doc).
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
        if len(self.prior_precision) != 2 or min(self.prior_precision) <= 0:
            raise ValueError(f"prior_precision: need two values > 0, got {self.prior_precision}")
        if self.prior_noise_var <= 0 or self.prior_noise_dof < 0:
            raise ValueError("prior_noise_var must be > 0 and prior_noise_dof >= 0")
        if self.init_grid < 1:
            raise ValueError(f"init_grid: must be >= 1, got {self.init_grid}")


class VoxelKernelField:
    """Disturbance field f(x) = A Σ_j exp(−½ Q_ℓ(x − c_j)) + b with Bayesian [A, b].

    Parameters
    ----------
    config: fitting and prior settings.
    fixed_length_scales_m: (ℓxy, ℓz) to use instead of fitting the shape — the
        per-class shape prior of §IV-D-2 (see :class:`ShapePriorTable`).
    instance_spread: relative std ρ ≥ 0 of the intensity between instances of a class
        (default 0): adds (ρ·A)² to Var[A] in the predictive std, so μ + κσ of a field
        used for another object than the one it was learned on allows it to be stronger.
    voxel_weight: w > 0 on every voxel's kernel, φ = w Σ_j k(x − c_j) (default 1): an
        instance mapped only in part is weighted up to the learned cause's voxel count
        (:class:`~dfm2.agent.instance_fields.InstanceFields`).

    Learned attributes (after ``fit``)
    ----------------------------------
    centers_: (V, 3) voxel centres [m, world].
    length_scale_xy_, length_scale_z_: ℓxy, ℓz [m].
    intensity_, offset_: posterior means of A and b.
    weight_mean_: (2,) [A, b]; weight_cov_: (2, 2) Σ_w; noise_var_: σ_n²; n_samples_.
    """

    def __init__(
        self,
        config: KernelFieldConfig | None = None,
        *,
        fixed_length_scales_m: tuple[float, float] | None = None,
        instance_spread: float = 0.0,
        voxel_weight: float = 1.0,
    ) -> None:
        self.config = config or KernelFieldConfig()
        self.instance_spread = check_positive(instance_spread, "instance_spread", allow_zero=True)
        self.voxel_weight = check_positive(voxel_weight, "voxel_weight")
        if fixed_length_scales_m is not None:
            ls = as_float_array(fixed_length_scales_m, "fixed_length_scales_m", ndim=1)
            if ls.shape != (2,) or np.any(ls <= 0):
                raise ValueError(
                    f"fixed_length_scales_m: need (ℓxy, ℓz) > 0, got {fixed_length_scales_m}"
                )
            fixed_length_scales_m = (float(ls[0]), float(ls[1]))
        self.fixed_length_scales_m = fixed_length_scales_m
        self._post: IntensityPosterior | None = None
        self._solved: tuple[FloatArray, FloatArray, float] | None = None

    # ------------------------------------------------------------------ fitting
    def fit(self, centers: ArrayLike, X: ArrayLike, d: ArrayLike) -> VoxelKernelField:
        """Fit shape (unless fixed) and intensity posterior.

        centers: (V, 3) cause-voxel centres [m, world]; X: (N, 3) sample positions
        [m, world]; d: (N,) observed signal at X. Returns ``self``.
        """
        C = as_points(centers, "centers")
        X = as_points(X, "X")
        d = as_float_array(d, "d", ndim=1)
        check_same_length(X, "X", d, "d")
        if self.fixed_length_scales_m is None:
            if len(d) < 4:
                raise ValueError(f"d: fitting the shape needs at least 4 samples, got {len(d)}")
            if np.ptp(d) == 0:
                raise ValueError(
                    "d: is constant, so the disturbance shape cannot be identified "
                    "(give fixed_length_scales_m or collect more varied samples)"
                )
            ls, phi = self._fit_shape(C, X, d)
            self._set_shape(C, ls)
            phi = self.voxel_weight * phi  # a constant weight leaves the best shape as is
        else:
            self._set_shape(C, self.fixed_length_scales_m)
            phi = self._phi(X)
        self._post = IntensityPosterior()
        self._post.add(phi, d)
        self._refresh()
        return self

    def partial_fit(
        self, X: ArrayLike, d: ArrayLike, centers: ArrayLike | None = None
    ) -> VoxelKernelField:
        """Add observations to the intensity posterior with the shape held fixed.

        An exact recursive update of the sufficient statistics (no refit). On an
        unfitted field ``centers`` and ``fixed_length_scales_m`` are required.
        """
        if self._post is None:
            if centers is None or self.fixed_length_scales_m is None:
                raise ValueError(
                    "centers: partial_fit on an unfitted field needs centers and "
                    "fixed_length_scales_m (or call fit first)"
                )
            self._set_shape(as_points(centers, "centers"), self.fixed_length_scales_m)
            self._post = IntensityPosterior()
        elif centers is not None:
            raise ValueError("centers: only accepted on the first partial_fit of an unfitted field")
        X = as_points(X, "X")
        d = as_float_array(d, "d", ndim=1)
        check_same_length(X, "X", d, "d")
        self._post.add(self._phi(X), d)
        self._refresh()
        return self

    def _fit_shape(
        self, C: FloatArray, X: FloatArray, d: FloatArray
    ) -> tuple[tuple[float, float], FloatArray]:
        """(ℓxy, ℓz) [m] minimising the VarPro cost, and φ_ker (N,) at X for that shape."""
        cfg = self.config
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

    # --------------------------------------------------------------- prediction
    def predict(
        self, X: ArrayLike, return_std: bool = False
    ) -> FloatArray | tuple[FloatArray, FloatArray]:
        """Posterior mean (N,) of the signal at X (N, 3) [m, world]; and std (N,)."""
        self._check_fitted()
        X = as_points(X, "X", min_rows=0)
        phi = self._phi(X)
        mean = self.weight_mean_[0] * phi + self.weight_mean_[1]
        if not return_std:
            return mean
        s = self.weight_cov_
        a_var = s[0, 0] + (self.instance_spread * self.weight_mean_[0]) ** 2
        var = self.noise_var_ + a_var * phi**2 + 2.0 * s[0, 1] * phi + s[1, 1]
        return mean, np.sqrt(var)

    def kernel_features(self, X: ArrayLike) -> FloatArray:
        """φ_ker(X) (N,): the shape template's value at X (N, 3) [m, world]."""
        self._check_fitted()
        return self._phi(as_points(X, "X", min_rows=0))

    def score(self, X: ArrayLike, d: ArrayLike) -> float:
        """Coefficient of determination R² of the mean prediction on (X, d)."""
        d = as_float_array(d, "d", ndim=1)
        pred = self.predict(X)
        check_same_length(pred, "X", d, "d")
        ss_tot = float(((d - d.mean()) ** 2).sum())
        return 1.0 - float(((d - pred) ** 2).sum()) / ss_tot if ss_tot > 0 else 0.0

    # ----------------------------------------------------------- transfer / io
    def transfer(self, new_centers: ArrayLike) -> VoxelKernelField:
        """A fitted field for another instance of the same class: same shape and
        intensity posterior, new voxel centres (V', 3) [m, world]."""
        self._check_fitted()
        assert self._post is not None
        out = VoxelKernelField(
            self.config,
            fixed_length_scales_m=self.length_scales_m,
            instance_spread=self.instance_spread,
            voxel_weight=self.voxel_weight,
        )
        out._set_shape(as_points(new_centers, "new_centers"), self.length_scales_m)
        out._post = self._post.copy()
        out._refresh()
        return out

    def to_params(self) -> FieldParams:
        """The plain-data form stored in the danger library (centres kept separately)."""
        self._check_fitted()
        assert self._post is not None
        m, s, post = self.weight_mean_, self.weight_cov_, self._post
        return FieldParams(
            length_scale_xy_m=self.length_scale_xy_,
            length_scale_z_m=self.length_scale_z_,
            weight_mean=(float(m[0]), float(m[1])),
            weight_cov=((float(s[0, 0]), float(s[0, 1])), (float(s[1, 0]), float(s[1, 1]))),
            noise_var=float(self.noise_var_),
            n_samples=int(post.n),
            gram=tuple(tuple(float(v) for v in row) for row in post.gram),  # type: ignore[arg-type]
            moment=(float(post.moment[0]), float(post.moment[1])),
            sum_sq=float(post.sum_sq),
            config=_config_to_dict(self.config),
        )

    @classmethod
    def from_params(
        cls,
        params: FieldParams,
        centers: ArrayLike,
        instance_spread: float = 0.0,
        voxel_weight: float = 1.0,
    ) -> VoxelKernelField:
        """Rebuild a fitted field from library parameters and voxel centres (V, 3);
        ``instance_spread``, ``voxel_weight``: see the class doc (defaults: the
        instance it was learned on)."""
        cfg = KernelFieldConfig(**_config_from_dict(params.config))
        ls = (params.length_scale_xy_m, params.length_scale_z_m)
        out = cls(cfg, fixed_length_scales_m=ls, instance_spread=instance_spread,
                  voxel_weight=voxel_weight)  # fmt: skip
        out._set_shape(as_points(centers, "centers"), ls)
        out._post = IntensityPosterior(
            np.array(params.gram, dtype=float),
            np.array(params.moment, dtype=float),
            float(params.sum_sq),
            int(params.n_samples),
        )
        out._refresh()
        return out

    # ----------------------------------------------------------------- helpers
    @property
    def length_scales_m(self) -> tuple[float, float]:
        """(ℓxy, ℓz) [m] of the fitted field."""
        self._check_fitted()
        return (self.length_scale_xy_, self.length_scale_z_)

    @property
    def is_fitted(self) -> bool:
        """Whether the field has a shape and a posterior."""
        return self._post is not None

    def _check_fitted(self) -> None:
        if self._post is None:
            raise ValueError(
                "VoxelKernelField is not fitted: call fit(centers, X, d) or partial_fit first"
            )

    def _set_shape(self, C: FloatArray, ls: tuple[float, float]) -> None:
        self._template = KernelTemplate(C, ls, self.config.cutoff_sigmas)
        self.centers_ = self._template.centers_m
        self.length_scale_xy_, self.length_scale_z_ = self._template.length_scales_m

    def _phi(self, X: FloatArray) -> FloatArray:
        return self.voxel_weight * self._template(X)

    def _refresh(self) -> None:
        """Mark the posterior summary stale; it is recomputed on first use."""
        self._solved = None

    def _summary(self) -> tuple[FloatArray, FloatArray, float]:
        self._check_fitted()
        if self._solved is None:
            assert self._post is not None
            cfg = self.config
            mean, cov, noise_var = self._post.solve(
                cfg.prior_precision, cfg.prior_mean, cfg.prior_noise_var, cfg.prior_noise_dof
            )
            mean.flags.writeable = cov.flags.writeable = False  # cached: callers must not edit
            self._solved = (mean, cov, noise_var)
        return self._solved

    @property
    def weight_mean_(self) -> FloatArray:
        """(2,) posterior mean of w = [A, b]."""
        return self._summary()[0]

    @property
    def weight_cov_(self) -> FloatArray:
        """(2, 2) posterior covariance Σ_w of w = [A, b]."""
        return self._summary()[1]

    @property
    def noise_var_(self) -> float:
        """Aleatoric noise variance σ_n² estimated from the residuals."""
        return self._summary()[2]

    @property
    def intensity_(self) -> float:
        """A, posterior mean amplitude per unit φ_ker."""
        return float(self._summary()[0][0])

    @property
    def offset_(self) -> float:
        """b, posterior mean baseline (the signal's noise floor away from the hazard)."""
        return float(self._summary()[0][1])

    @property
    def n_samples_(self) -> int:
        """Number of observations behind the posterior."""
        self._check_fitted()
        assert self._post is not None
        return self._post.n

    def __repr__(self) -> str:
        if not self.is_fitted:
            return "VoxelKernelField(unfitted)"
        return (
            f"VoxelKernelField(V={len(self.centers_)}, ℓxy={self.length_scale_xy_:.3g} m, "
            f"ℓz={self.length_scale_z_:.3g} m, A={self.intensity_:.3g}, b={self.offset_:.3g}, "
            f"σn={np.sqrt(self.noise_var_):.3g}, N={self.n_samples_})"
        )


@lru_cache(maxsize=8)
def _start_grid(lo: float, hi: float, n: int) -> FloatArray:
    """(n², 2) log-spaced starting shapes over the inner 80 % of [lo, hi] [log m]
    (cached, read-only)."""
    axis = np.linspace(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), n)
    grid = np.column_stack([np.repeat(axis, n), np.tile(axis, n)])
    grid.flags.writeable = False
    return grid


def _config_to_dict(cfg: KernelFieldConfig) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()}


def _config_from_dict(data: dict[str, Any]) -> dict[str, Any]:
    known = KernelFieldConfig.__dataclass_fields__
    unknown = set(data) - set(known)
    if unknown:
        raise ValueError(f"field params config: unknown key(s) {sorted(unknown)}")
    return {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
