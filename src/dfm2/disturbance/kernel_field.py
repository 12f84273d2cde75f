"""Voxel-centric anisotropic kernel field with a Bayesian intensity posterior (§IV-D).

The disturbance a robot feels at world position x [m, world frame ENU] is modelled as

    f(x) = A · φ_ker(x) + b,    φ_ker(x) = Σ_j exp(−½ Q_ℓ(x − c_j)),
    Q_ℓ(δ) = (δx² + δy²) / ℓxy² + δz² / ℓz²,

with c_j the centres of the hazard's cause voxels (paper Eqs. 3–5). One kernel shape
is shared by every voxel, so what is learned on one instance transfers to another
instance of the same class with different voxels (:meth:`VoxelKernelField.transfer`).

Fitting (:meth:`VoxelKernelField.fit`)
    For fixed ℓ the model is linear in w = [A, b], so the shape is found by variable
    projection over θ = log ℓ: Levenberg–Marquardt from the best point of a small
    grid, bounded SLSQP should the optimum lie outside ``length_scale_bounds_m``
    (:mod:`.shape_fit`).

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
    predict alike, so both see the same model). Outside ``support_box_m`` φ_ker is
    exactly 0 and the prediction is the field's floor; queries far from a hazard
    cost almost nothing (:class:`~.kernel.KernelTemplate`).

Estimator contract (scikit-learn's)
    The constructor only stores its arguments; ``get_params`` / ``set_params`` and
    ``sklearn.base.clone`` work on them. They are checked where they are read (``fit``
    and ``partial_fit`` check them all; ``predict`` the two it reads), with a
    ``ValueError`` naming the parameter. Learned values end in ``_``; anything that
    reads them on an unfitted field raises :class:`~.base.NotFittedError`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.base import BaseEstimator

from dfm2._checks import CONSTANT_RTOL, as_points, check_same_length, is_constant
from dfm2.disturbance.base import FieldParams, NotFittedError
from dfm2.disturbance.config import (
    KernelFieldConfig,
    check_config,
    check_length_scales,
    check_number,
    check_signal,
    config_from_dict,
    config_to_dict,
)
from dfm2.disturbance.kernel import KernelTemplate
from dfm2.disturbance.posterior import IntensityPosterior
from dfm2.disturbance.shape_fit import fit_shape

__all__ = ["KernelFieldConfig", "VoxelKernelField"]

FloatArray = NDArray[np.float64]


class VoxelKernelField(BaseEstimator):
    """Disturbance field f(x) = A Σ_j exp(−½ Q_ℓ(x − c_j)) + b with Bayesian [A, b].

    The constructor stores its arguments as given; they are checked where they are
    read. ``instance_spread`` and ``voxel_weight`` are read at each call that uses
    them, so changing them on a fitted field takes effect without a refit.

    Parameters
    ----------
    config: fitting and prior settings (None: the defaults).
    fixed_length_scales_m: (ℓxy, ℓz) to use instead of fitting the shape — the
        per-class shape prior of §IV-D-2 (see :class:`ShapePriorTable`).
    instance_spread: relative std ρ ≥ 0 of the intensity between instances of a class
        (default 0): adds (ρ·A)² to Var[A] in the predictive std, so μ + κσ of a field
        used for another object than the one it was learned on allows it to be stronger.
    voxel_weight: w > 0 on every voxel's kernel, φ = w Σ_j k(x − c_j) (default 1): an
        instance mapped only in part is weighted up to the learned cause's voxel count
        (:class:`~dfm2.agent.instance_fields.InstanceFields`).

    Attributes
    ----------
    config_: the :class:`KernelFieldConfig` the field was fitted with.
    centers_: (V, 3) voxel centres [m, world].
    length_scale_xy_, length_scale_z_: ℓxy, ℓz [m].
    intensity_, offset_: posterior means of A and b.
    weight_mean_: (2,) [A, b]; weight_cov_: (2, 2) Σ_w; noise_var_: σ_n²; n_samples_.
        All learned by ``fit`` (or a first ``partial_fit``).
    """

    # learned in fit / partial_fit (not set by the constructor)
    _post: IntensityPosterior  # sufficient statistics of the data
    _template: KernelTemplate  # φ_ker on centers_ with the learned shape
    _solved: tuple[FloatArray, FloatArray, float] | None  # cached posterior summary

    def __init__(
        self,
        config: KernelFieldConfig | None = None,
        *,
        fixed_length_scales_m: tuple[float, float] | None = None,
        instance_spread: float = 0.0,
        voxel_weight: float = 1.0,
    ) -> None:
        self.config = config
        self.fixed_length_scales_m = fixed_length_scales_m
        self.instance_spread = instance_spread
        self.voxel_weight = voxel_weight

    def set_params(self, **params: Any) -> VoxelKernelField:
        """Set constructor parameters by name and return ``self``; ``ValueError``
        names every unknown one (values are checked by the next ``fit``)."""
        valid = sorted(self.get_params(deep=False))
        unknown = sorted(set(params) - set(valid))
        if unknown:
            raise ValueError(
                f"set_params: unknown parameter(s) {unknown} for VoxelKernelField (known: {valid})"
            )
        return super().set_params(**params)

    # ------------------------------------------------------------------ fitting
    def fit(self, centers: ArrayLike, X: ArrayLike, d: ArrayLike) -> VoxelKernelField:
        """Fit shape (unless fixed) and intensity posterior.

        centers: (V, 3) cause-voxel centres [m, world]; X: (N, 3) sample positions
        [m, world]; d: (N,) observed signal at X. Returns ``self``.
        """
        cfg, fixed_ls = self._checked_params()
        C = as_points(centers, "centers")
        X = as_points(X, "X")
        d = check_signal(d, "d")
        check_same_length(X, "X", d, "d")
        if fixed_ls is None:
            if len(d) < 4:
                raise ValueError(f"d: fitting the shape needs at least 4 samples, got {len(d)}")
            if is_constant(d):
                raise ValueError(
                    "d: is constant (to within 1e-9 of its magnitude), so the disturbance "
                    "shape cannot be identified "
                    "(give fixed_length_scales_m or collect more varied samples)"
                )
            ls, phi = fit_shape(C, X, d, cfg)
            self._set_shape(C, ls, cfg)
            phi = self._weight() * phi  # a constant weight leaves the best shape as is
        else:
            self._set_shape(C, fixed_ls, cfg)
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
        X: (N, 3) sample positions [m, world]; d: (N,) signal at X. Returns ``self``.
        """
        start = None
        if not self.is_fitted:
            cfg, fixed_ls = self._checked_params()
            if centers is None or fixed_ls is None:
                raise NotFittedError(
                    "VoxelKernelField is not fitted: call fit(centers, X, d) first, or give "
                    "partial_fit centers= and the field fixed_length_scales_m (got "
                    f"centers={'None' if centers is None else 'given'}, "
                    f"fixed_length_scales_m={fixed_ls})"
                )
            start = (as_points(centers, "centers"), fixed_ls, cfg)
        elif centers is not None:
            raise ValueError("centers: only accepted on the first partial_fit of an unfitted field")
        X = as_points(X, "X")
        d = check_signal(d, "d")
        check_same_length(X, "X", d, "d")
        if start is not None:  # inputs checked: only now does the field change
            self._set_shape(*start)
            self._post = IntensityPosterior()
        self._post.add(self._phi(X), d)
        self._refresh()
        return self

    # --------------------------------------------------------------- prediction
    def predict(
        self, X: ArrayLike, return_std: bool = False
    ) -> FloatArray | tuple[FloatArray, FloatArray]:
        """Posterior mean (N,) of the signal at X (N, 3) [m, world]; and std (N,)."""
        self._check_fitted("predict")
        X = as_points(X, "X", min_rows=0)
        phi = self._phi(X)
        mean = self.weight_mean_[0] * phi + self.weight_mean_[1]
        if not return_std:
            return mean
        s = self.weight_cov_
        spread = check_number(self.instance_spread, "instance_spread", allow_zero=True)
        a_var = s[0, 0] + (spread * self.weight_mean_[0]) ** 2
        var = self.noise_var_ + a_var * phi**2 + 2.0 * s[0, 1] * phi + s[1, 1]
        return mean, np.sqrt(var)

    def kernel_features(self, X: ArrayLike) -> FloatArray:
        """φ_ker(X) (N,): the shape template's value at X (N, 3) [m, world]."""
        self._check_fitted("kernel_features")
        return self._phi(as_points(X, "X", min_rows=0))

    def score(self, X: ArrayLike, d: ArrayLike) -> float:
        """Coefficient of determination R² of the mean prediction on (X, d). For a
        constant ``d`` (values agreeing to 1e-9 of their magnitude, whose float
        variance may still be 1e-33: ``dfm2._checks.is_constant``) R² is undefined:
        1.0 for a prediction equal to it to that tolerance, else 0.0 (scikit-learn's
        convention). ``d`` is checked like ``fit``'s (finite, |d| ≤ 1e100)."""
        self._check_fitted("score")
        d = check_signal(d, "d")
        pred = self.predict(X)
        check_same_length(pred, "X", d, "d")
        ss_res = float(((d - pred) ** 2).sum())
        if is_constant(d):
            tol = CONSTANT_RTOL * float(np.max(np.abs(d), initial=0.0))
            return 1.0 if ss_res <= tol**2 * max(d.size, 1) else 0.0
        return 1.0 - ss_res / float(((d - d.mean()) ** 2).sum())

    # ----------------------------------------------------------- transfer / io
    def transfer(self, new_centers: ArrayLike) -> VoxelKernelField:
        """A fitted field for another instance of the same class: same shape and
        intensity posterior, new voxel centres (V', 3) [m, world]."""
        self._check_fitted("transfer")
        out = VoxelKernelField(
            self.config_,
            fixed_length_scales_m=self.length_scales_m,
            instance_spread=self.instance_spread,
            voxel_weight=self.voxel_weight,
        )
        out._set_shape(as_points(new_centers, "new_centers"), self.length_scales_m, self.config_)
        out._post = self._post.copy()
        out._refresh()
        return out

    def to_params(self) -> FieldParams:
        """The plain-data form stored in the danger library (centres kept separately)."""
        self._check_fitted("to_params")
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
            config=config_to_dict(self.config_),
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
        ls = (params.length_scale_xy_m, params.length_scale_z_m)
        out = cls(
            config_from_dict(params.config),
            fixed_length_scales_m=ls,
            instance_spread=instance_spread,
            voxel_weight=voxel_weight,
        )
        cfg, checked_ls = out._checked_params()  # a fitted field comes out: check now
        assert checked_ls is not None
        out._set_shape(as_points(centers, "centers"), checked_ls, cfg)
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
        self._check_fitted("length_scales_m")
        return (self.length_scale_xy_, self.length_scale_z_)

    @property
    def support_box_m(self) -> FloatArray:
        """(2, 3) [lo, hi] corners [m, world] of a box outside which φ_ker = 0 exactly:
        there ``predict`` gives mean ``offset_`` and std √(σ_n² + Σ_w[b, b])."""
        self._check_fitted("support_box_m")
        return self._template.support_box_m

    @property
    def is_fitted(self) -> bool:
        """Whether the field has a shape and a posterior."""
        return getattr(self, "_post", None) is not None

    def __sklearn_is_fitted__(self) -> bool:
        """For ``sklearn.utils.validation.check_is_fitted``."""
        return self.is_fitted

    def _check_fitted(self, what: str) -> None:
        if not self.is_fitted:
            raise NotFittedError(
                f"VoxelKernelField is not fitted: call fit(centers, X, d) (or partial_fit "
                f"with centers= and fixed_length_scales_m) before {what}"
            )

    def _checked_params(self) -> tuple[KernelFieldConfig, tuple[float, float] | None]:
        """Every constructor parameter checked; (config, fixed length scales) resolved."""
        cfg = check_config(self.config)
        fixed_ls = check_length_scales(self.fixed_length_scales_m, "fixed_length_scales_m")
        check_number(self.instance_spread, "instance_spread", allow_zero=True)
        self._weight()
        return cfg, fixed_ls

    def _weight(self) -> float:
        """``voxel_weight`` checked."""
        return check_number(self.voxel_weight, "voxel_weight")

    def _set_shape(self, C: FloatArray, ls: tuple[float, float], cfg: KernelFieldConfig) -> None:
        self.config_ = cfg
        self._template = KernelTemplate(C, ls, cfg.cutoff_sigmas)
        self.centers_ = self._template.centers_m
        self.length_scale_xy_, self.length_scale_z_ = self._template.length_scales_m

    def _phi(self, X: FloatArray) -> FloatArray:
        return self._weight() * self._template(X)

    def _refresh(self) -> None:
        """Mark the posterior summary stale; it is recomputed on first use."""
        self._solved = None

    def _summary(self, what: str) -> tuple[FloatArray, FloatArray, float]:
        self._check_fitted(what)
        if self._solved is None:
            cfg = self.config_
            mean, cov, noise_var = self._post.solve(
                cfg.prior_precision, cfg.prior_mean, cfg.prior_noise_var, cfg.prior_noise_dof
            )
            mean.flags.writeable = cov.flags.writeable = False  # cached: callers must not edit
            self._solved = (mean, cov, noise_var)
        return self._solved

    @property
    def weight_mean_(self) -> FloatArray:
        """(2,) posterior mean of w = [A, b]."""
        return self._summary("weight_mean_")[0]

    @property
    def weight_cov_(self) -> FloatArray:
        """(2, 2) posterior covariance Σ_w of w = [A, b]."""
        return self._summary("weight_cov_")[1]

    @property
    def noise_var_(self) -> float:
        """Aleatoric noise variance σ_n² estimated from the residuals."""
        return self._summary("noise_var_")[2]

    @property
    def intensity_(self) -> float:
        """A, posterior mean amplitude per unit φ_ker."""
        return float(self._summary("intensity_")[0][0])

    @property
    def offset_(self) -> float:
        """b, posterior mean baseline (the signal's noise floor away from the hazard)."""
        return float(self._summary("offset_")[0][1])

    @property
    def n_samples_(self) -> int:
        """Number of observations behind the posterior."""
        self._check_fitted("n_samples_")
        return self._post.n

    def __repr__(self) -> str:
        if not self.is_fitted:
            return "VoxelKernelField(unfitted)"
        return (
            f"VoxelKernelField(V={len(self.centers_)}, ℓxy={self.length_scale_xy_:.3g} m, "
            f"ℓz={self.length_scale_z_:.3g} m, A={self.intensity_:.3g}, b={self.offset_:.3g}, "
            f"σn={np.sqrt(self.noise_var_):.3g}, N={self.n_samples_})"
        )
