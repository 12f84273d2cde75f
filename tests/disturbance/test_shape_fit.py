"""The shape search behind VoxelKernelField.fit: pair kernels, the VarPro residual
and its Jacobian, optimality of the result, and the bounded fall-back."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from dfm2.disturbance import KernelFieldConfig, VoxelKernelField
from dfm2.disturbance.kernel import KernelPairs, anisotropic_kernel_sum
from dfm2.disturbance.posterior import IntensityProfile
from dfm2.eval.characterise.synthetic import SyntheticFanConfig, sample_passes

REALISTIC = SyntheticFanConfig(intensity=0.06, noise_std=0.02)


def _data(cfg: SyntheticFanConfig = REALISTIC, seed: int = 3):
    return sample_passes(cfg, np.random.default_rng(seed))


def _residual(pairs: KernelPairs, profile: IntensityProfile, theta: np.ndarray):
    pairs.phi_and_grad(theta, out=profile.features)
    rho, jac_t = profile.residual()
    return rho.copy(), jac_t.copy()


@pytest.mark.parametrize("max_ls", [5.0, 0.3], ids=["all-pairs", "pairs-within-reach"])
def test_pair_kernels_match_the_dense_reference(max_ls: float) -> None:
    data = _data()
    pairs = KernelPairs(data.X_m, data.centers_m, max_ls)
    shapes = np.log([[0.3, 0.25], [0.2, 0.1], [0.05, 0.05]])
    ref = np.stack([anisotropic_kernel_sum(data.X_m, data.centers_m, np.exp(s)) for s in shapes])
    assert ref[0].max() > 0.5  # the check is not vacuous
    np.testing.assert_allclose(pairs.phi(shapes), ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(pairs.phi_and_grad(shapes[0])[0], ref[0], rtol=1e-12, atol=1e-15)


def test_pair_kernel_gradient_matches_finite_differences() -> None:
    data = _data()
    pairs = KernelPairs(data.X_m, data.centers_m, 5.0)
    theta, h = np.log([0.6, 0.35]), 1e-6
    grad = pairs.phi_and_grad(theta)[1:]
    for i in range(2):
        e = np.eye(2)[i] * h
        fd = (pairs.phi(theta + e)[0] - pairs.phi(theta - e)[0]) / (2 * h)
        np.testing.assert_allclose(grad[i], fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize(
    ("precision", "mean"), [((1e-2, 1e-2), (0.0, 0.0)), ((0.5, 0.3), (0.2, -0.1))]
)
def test_profile_residual_is_the_cost_and_its_jacobian_is_exact(precision, mean) -> None:
    data = _data(SyntheticFanConfig(intensity=0.06, noise_std=0.02, offset=0.3))
    pairs = KernelPairs(data.X_m, data.centers_m, 5.0)
    profile = IntensityProfile(data.d, precision, mean)
    theta, h = np.log([0.5, 0.3]), 1e-6
    rho, jac_t = _residual(pairs, profile, theta)
    assert rho @ rho == pytest.approx(profile.cost(pairs.phi(theta))[0], rel=1e-12)
    for i in range(2):
        e = np.eye(2)[i] * h
        fd = (_residual(pairs, profile, theta + e)[0] - _residual(pairs, profile, theta - e)[0]) / (
            2 * h
        )
        np.testing.assert_allclose(jac_t[i], fd, rtol=1e-5, atol=1e-8)
    # The optimal [A, b] of the profile is the posterior mean the field reports.
    field = VoxelKernelField(
        KernelFieldConfig(prior_precision=precision, prior_mean=mean),
        fixed_length_scales_m=tuple(np.exp(theta)),
    ).fit(data.centers_m, data.X_m, data.d)
    a, b = field.weight_mean_
    r = data.d - a * field.kernel_features(data.X_m) - b
    j = r @ r + precision[0] * (a - mean[0]) ** 2 + precision[1] * (b - mean[1]) ** 2
    assert rho @ rho == pytest.approx(j * profile.unit**2, rel=1e-9)


def _best_cost(data, cfg: KernelFieldConfig) -> tuple[float, IntensityProfile, KernelPairs]:
    """The box minimum of the VarPro cost by tight SLSQP from a 7 x 7 grid of starts."""
    pairs = KernelPairs(data.X_m, data.centers_m, cfg.length_scale_bounds_m[1])
    profile = IntensityProfile(data.d, cfg.prior_precision, cfg.prior_mean)

    def cost(theta):
        rho, jac_t = _residual(pairs, profile, theta)
        return rho @ rho, 2 * jac_t @ rho

    lo, hi = np.log(cfg.length_scale_bounds_m)
    best = np.inf
    for start in np.stack(np.meshgrid(*[np.linspace(lo, hi, 7)] * 2), -1).reshape(-1, 2):
        tight = {"ftol": 1e-15, "maxiter": 500}
        res = minimize(cost, start, jac=True, method="SLSQP", bounds=[(lo, hi)] * 2, options=tight)
        best = min(best, cost(res.x)[0])
    return best, profile, pairs


@pytest.mark.parametrize("seed", range(1, 6))
def test_fit_reaches_the_minimum_of_the_shape_cost(seed: int) -> None:
    """The global box minimum (to the cut-off's tiny steps in the cost), and a
    stationary point to far below what ftol-1e-8 SLSQP reached (~5e-5)."""
    data = _data(seed=seed)
    cfg = KernelFieldConfig()
    field = VoxelKernelField(cfg).fit(data.centers_m, data.X_m, data.d)
    best, profile, pairs = _best_cost(data, cfg)
    rho, jac_t = _residual(pairs, profile, np.log(field.length_scales_m))
    assert rho @ rho == pytest.approx(best, rel=1e-4)
    assert np.abs(2 * jac_t @ rho).max() < 2e-6


def test_optimum_beyond_the_bounds_ends_on_the_bound() -> None:
    """The true spread (0.7 m, 0.4 m) lies above the allowed 0.05–0.3 m: the
    unconstrained search leaves the box and the bounded search finishes on its edge."""
    data = _data(SyntheticFanConfig(intensity=0.8, noise_std=0.02), seed=4)
    cfg = KernelFieldConfig(length_scale_bounds_m=(0.05, 0.3))
    field = VoxelKernelField(cfg).fit(data.centers_m, data.X_m, data.d)
    assert field.length_scale_xy_ == pytest.approx(0.3, rel=1e-9)
    assert 0.05 <= field.length_scale_z_ <= 0.3
    best, profile, pairs = _best_cost(data, cfg)
    got = profile.cost(pairs.phi(np.log(field.length_scales_m)))[0]
    assert got == pytest.approx(best, rel=1e-6)


def test_one_flight_height_leaves_a_finite_in_bounds_shape() -> None:
    """Every sample and every voxel at one height: ℓz has no effect on the cost."""
    rng = np.random.default_rng(5)
    centers = np.column_stack([np.zeros(6), np.linspace(-0.5, 0.5, 6), np.full(6, 1.5)])
    X = np.column_stack([rng.uniform(0.2, 2, 30), rng.uniform(-2, 2, 30), np.full(30, 1.5)])
    d = 0.3 * anisotropic_kernel_sum(X, centers, (0.6, 0.4)) + rng.normal(0, 0.01, 30)
    field = VoxelKernelField().fit(centers, X, d)
    assert field.length_scale_xy_ == pytest.approx(0.6, rel=0.15)
    assert 0.05 <= field.length_scale_z_ <= 5.0
    assert np.all(np.isfinite(field.predict(X, return_std=True)))


def test_samples_beyond_every_kernel_still_fit() -> None:
    """No sample within reach of any voxel for any allowed ℓ: A is unidentified, the
    fit still returns a finite, in-bounds field whose std is large at the hazard."""
    centers = np.array([[0.0, 0.0, 1.0], [0.2, 0.0, 1.0]])
    X = np.column_stack([np.linspace(30, 35, 10), np.zeros(10), np.ones(10)])
    d = 0.05 + 0.01 * np.random.default_rng(6).standard_normal(10)
    field = VoxelKernelField().fit(centers, X, d)
    assert 0.05 <= field.length_scale_xy_ <= 5.0 and 0.05 <= field.length_scale_z_ <= 5.0
    _, std = field.predict(np.array([[0.0, 0.0, 1.0], [32.0, 0.0, 1.0]]), return_std=True)
    assert np.all(np.isfinite(std)) and std[0] > 5 * std[1]
