"""VoxelKernelField: recovery, uncertainty, recursive updates, transfer, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.disturbance import FieldParams, KernelFieldConfig, NotFittedError, VoxelKernelField
from dfm2.disturbance import kernel as kernel_module
from dfm2.disturbance.kernel import KernelTemplate, anisotropic_kernel_sum
from dfm2.eval.characterise.synthetic import SyntheticFanConfig, sample_passes, truth_mean

ISSUE_CASE = SyntheticFanConfig(intensity=0.8, offset=0.05, noise_std=0.05)


def _fit(cfg: SyntheticFanConfig, seed: int) -> tuple[VoxelKernelField, object]:
    data = sample_passes(cfg, np.random.default_rng(seed))
    return VoxelKernelField().fit(data.centers_m, data.X_m, data.d), data


def test_issue_case_recovers_shape_and_intensity_within_15_percent() -> None:
    field, data = _fit(ISSUE_CASE, seed=1)
    assert len(data.centers_m) == 20 and len(data.d) == 40
    assert field.length_scale_xy_ == pytest.approx(0.7, rel=0.15)
    assert field.length_scale_z_ == pytest.approx(0.4, rel=0.15)
    assert field.intensity_ == pytest.approx(0.8, rel=0.15)
    assert field.offset_ == pytest.approx(0.05, abs=0.05)
    assert np.sqrt(field.noise_var_) == pytest.approx(0.05, rel=0.35)


@pytest.mark.parametrize("seed", range(1, 31))
def test_recovery_at_realistic_magnitude(seed: int) -> None:
    """A fan peaking near 0.8 m of tracking error with 2 cm noise, thirty seeds."""
    cfg = SyntheticFanConfig(intensity=0.06, noise_std=0.02)
    field, _ = _fit(cfg, seed)
    assert field.length_scale_xy_ == pytest.approx(0.7, rel=0.15)
    assert field.length_scale_z_ == pytest.approx(0.4, rel=0.15)
    assert field.intensity_ == pytest.approx(0.06, rel=0.15)


def test_std_larger_inside_unvisited_template_and_sigma_n_far_away() -> None:
    field, data = _fit(ISSUE_CASE, seed=2)
    _, std_visited = field.predict(data.X_m, return_std=True)
    face_center = np.array([[0.0, 0.0, 1.5]])  # on the fan face: template high, no samples
    _, std_inside = field.predict(face_center, return_std=True)
    assert std_inside[0] > std_visited.max()
    _, std_far = field.predict(np.array([[30.0, -20.0, 1.5]]), return_std=True)
    sigma_n = np.sqrt(field.noise_var_)
    assert std_far[0] == pytest.approx(sigma_n, rel=0.10)
    assert std_far[0] >= sigma_n


def test_mean_prediction_tracks_truth_off_the_passes() -> None:
    field, _ = _fit(ISSUE_CASE, seed=3)
    rng = np.random.default_rng(7)
    X = rng.uniform([0.3, -2.0, 1.2], [1.2, 2.0, 2.1], size=(200, 3))
    err = field.predict(X) - truth_mean(ISSUE_CASE, X)
    assert np.sqrt(np.mean(err**2)) < 3 * ISSUE_CASE.noise_std


def test_partial_fit_stream_equals_batch_posterior() -> None:
    data = sample_passes(ISSUE_CASE, np.random.default_rng(4))
    shape_fit = VoxelKernelField().fit(data.centers_m, data.X_m[:12], data.d[:12])
    stream = shape_fit.transfer(data.centers_m)
    for x, d in zip(data.X_m[12:], data.d[12:], strict=True):
        stream.partial_fit(x[None, :], np.array([d]))
    batch = VoxelKernelField(fixed_length_scales_m=shape_fit.length_scales_m)
    batch.fit(data.centers_m, data.X_m, data.d)
    assert stream.n_samples_ == batch.n_samples_ == 40
    np.testing.assert_allclose(stream.weight_mean_, batch.weight_mean_, rtol=0, atol=1e-8)
    np.testing.assert_allclose(stream.weight_cov_, batch.weight_cov_, rtol=0, atol=1e-8)
    assert stream.noise_var_ == pytest.approx(batch.noise_var_, abs=1e-8)


def test_partial_fit_from_unfitted_with_class_prior_equals_fit() -> None:
    data = sample_passes(ISSUE_CASE, np.random.default_rng(5))
    online = VoxelKernelField(fixed_length_scales_m=(0.7, 0.4))
    online.partial_fit(data.X_m[:1], data.d[:1], centers=data.centers_m)
    online.partial_fit(data.X_m[1:], data.d[1:])
    batch = VoxelKernelField(fixed_length_scales_m=(0.7, 0.4)).fit(data.centers_m, data.X_m, data.d)
    np.testing.assert_allclose(online.weight_mean_, batch.weight_mean_, atol=1e-8)
    np.testing.assert_allclose(online.weight_cov_, batch.weight_cov_, atol=1e-8)


def test_uncertainty_shrinks_as_data_arrive() -> None:
    data = sample_passes(ISSUE_CASE, np.random.default_rng(6))
    field = VoxelKernelField(fixed_length_scales_m=(0.7, 0.4))
    field.partial_fit(data.X_m[:5], data.d[:5], centers=data.centers_m)
    var_a_before = field.weight_cov_[0, 0]
    field.partial_fit(data.X_m[5:], data.d[5:])
    assert field.weight_cov_[0, 0] < var_a_before


def test_transfer_keeps_shape_and_posterior_on_new_voxels() -> None:
    field, data = _fit(ISSUE_CASE, seed=8)
    moved = data.centers_m + np.array([10.0, 5.0, 0.0])
    other = field.transfer(moved)
    assert other.length_scales_m == field.length_scales_m
    np.testing.assert_array_equal(other.weight_mean_, field.weight_mean_)
    np.testing.assert_array_equal(other.weight_cov_, field.weight_cov_)
    X = data.X_m
    np.testing.assert_allclose(other.predict(X + [10.0, 5.0, 0.0]), field.predict(X))
    other.partial_fit(X[:3] + [10.0, 5.0, 0.0], data.d[:3])
    assert field.n_samples_ == 40 and other.n_samples_ == 43  # the source is untouched


def test_params_round_trip_rebuilds_identical_field() -> None:
    field, data = _fit(ISSUE_CASE, seed=9)
    params = FieldParams.from_dict(field.to_params().to_dict())
    rebuilt = VoxelKernelField.from_params(params, data.centers_m)
    X = np.random.default_rng(3).uniform(-3, 3, size=(50, 3))
    mean_a, std_a = field.predict(X, return_std=True)
    mean_b, std_b = rebuilt.predict(X, return_std=True)
    np.testing.assert_allclose(mean_a, mean_b, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(std_a, std_b, rtol=1e-12, atol=1e-12)
    assert params.intensity == pytest.approx(field.intensity_)


def test_cutoff_index_matches_dense_reference_for_large_batches() -> None:
    field, data = _fit(ISSUE_CASE, seed=10)
    rng = np.random.default_rng(11)
    X = rng.uniform([-6, -6, 0], [6, 6, 4], size=(5000, 3))  # many pairs: tree path
    ref = anisotropic_kernel_sum(X, data.centers_m, field.length_scales_m)
    np.testing.assert_allclose(field.kernel_features(X), ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(field.kernel_features(X[:3]), ref[:3], rtol=1e-12, atol=1e-15)
    far = field.kernel_features(np.array([[100.0, 0.0, 1.5]]))
    assert far[0] == 0.0


@pytest.mark.parametrize("tree", [False, True])
@pytest.mark.parametrize(("n_voxels", "spread_m"), [(1, 0.1), (20, 0.4), (150, 1.0), (900, 6.0)])
def test_block_and_tree_sums_match_the_dense_reference(
    n_voxels: int, spread_m: float, tree: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """One block or several (summed densely), or the dual-tree search (forced)."""
    if tree:
        monkeypatch.setattr(kernel_module, "_DENSE_PAIRS_MAX", 0)
    rng = np.random.default_rng(n_voxels)
    C = rng.normal([0.0, 0.0, 1.5], spread_m, size=(n_voxels, 3))
    pts = rng.uniform(-3 * spread_m - 4, 3 * spread_m + 4, size=(2000, 3)) + [0.0, 0.0, 1.5]
    template = KernelTemplate(C, (0.6, 0.35))
    ref = anisotropic_kernel_sum(pts, C, (0.6, 0.35))
    np.testing.assert_allclose(template(pts), ref, rtol=1e-12, atol=1e-15)
    lo, hi = template.support_box_m
    outside = np.any((pts < lo) | (pts > hi), axis=1)
    assert outside.any() and np.all(ref[outside] == 0.0)


def test_shape_stays_within_bounds_with_few_samples() -> None:
    data = sample_passes(ISSUE_CASE, np.random.default_rng(12))
    cfg = KernelFieldConfig(length_scale_bounds_m=(0.1, 3.0))
    field = VoxelKernelField(cfg).fit(data.centers_m, data.X_m[::8], data.d[::8])
    assert 0.1 <= field.length_scale_xy_ <= 3.0 and 0.1 <= field.length_scale_z_ <= 3.0
    assert np.all(np.isfinite(field.weight_cov_))


def test_singular_design_is_regularised_by_the_prior() -> None:
    """Every sample far from the hazard: A unidentifiable, but Σ_w stays finite and
    the std at the hazard is large."""
    centers = np.array([[0.0, 0.0, 1.0]])
    X = np.column_stack([np.linspace(20, 25, 10), np.zeros(10), np.ones(10)])
    d = 0.05 + 0.01 * np.random.default_rng(13).standard_normal(10)
    field = VoxelKernelField(fixed_length_scales_m=(0.5, 0.5)).fit(centers, X, d)
    _, std = field.predict(np.array([[0.0, 0.0, 1.0], [22.0, 0.0, 1.0]]), return_std=True)
    assert np.all(np.isfinite(std))
    assert std[0] > 5 * std[1]


# --------------------------------------------------------------------- bad input
@pytest.fixture
def clean() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    data = sample_passes(ISSUE_CASE, np.random.default_rng(14))
    return data.centers_m, data.X_m, data.d


@pytest.mark.parametrize(
    ("mutate", "name"),
    [
        (lambda c, X, d: (c, np.where(np.arange(X.size).reshape(X.shape) == 4, np.nan, X), d), "X"),
        (lambda c, X, d: (c, X, np.where(np.arange(d.size) == 2, np.inf, d)), "d"),
        (lambda c, X, d: (np.full_like(c, np.nan), X, d), "centers"),
        (lambda c, X, d: (c, X, d[:-1]), "d"),
        (lambda c, X, d: (c, X[:, :2], d), "X"),
        (lambda c, X, d: (c, X[:0], d[:0]), "X"),
        (lambda c, X, d: (c[:0], X, d), "centers"),
        (lambda c, X, d: (c, X, np.full_like(d, 0.3)), "d"),
        (lambda c, X, d: (c, X, d[:, None]), "d"),
    ],
    ids=[
        "nan-X",
        "inf-d",
        "nan-centers",
        "length",
        "X-2d",
        "no-samples",
        "empty-V",
        "const",
        "d-2d",
    ],
)
def test_fit_rejects_bad_input_naming_the_argument(clean, mutate, name) -> None:
    c, X, d = mutate(*clean)
    with pytest.raises(ValueError, match=rf"^{name}:"):
        VoxelKernelField().fit(c, X, d)


def test_unfitted_and_bad_config_errors(clean) -> None:
    c, X, d = clean
    with pytest.raises(ValueError, match="not fitted"):
        VoxelKernelField().predict(X)
    with pytest.raises(NotFittedError, match="centers=.*fixed_length_scales_m"):
        VoxelKernelField().partial_fit(X, d)
    bad_shape = VoxelKernelField(fixed_length_scales_m=(0.5, -1.0))  # stored, not checked
    with pytest.raises(ValueError, match="^fixed_length_scales_m:"):
        bad_shape.fit(c, X, d)
    with pytest.raises(ValueError, match="^length_scale_bounds_m:"):
        KernelFieldConfig(length_scale_bounds_m=(2.0, 1.0))
    field = VoxelKernelField().fit(c, X, d)
    with pytest.raises(ValueError, match="^X:"):
        field.predict(np.array([[0.0, np.nan, 1.0]]))
    with pytest.raises(ValueError, match="^field params:"):
        FieldParams.from_dict({"length_scale_xy_m": 1.0})


def test_instance_spread_widens_the_std_where_the_field_is_and_nowhere_else() -> None:
    field, data = _fit(ISSUE_CASE, seed=8)
    params = field.to_params()
    same = VoxelKernelField.from_params(params, data.centers_m)
    wide = VoxelKernelField.from_params(params, data.centers_m, instance_spread=0.5)
    near = data.centers_m[:5] + [0.1, 0.0, 0.0]
    far = data.centers_m[:5] + [40.0, 0.0, 0.0]
    m0, s0 = same.predict(np.vstack([near, far]), return_std=True)
    m1, s1 = wide.predict(np.vstack([near, far]), return_std=True)
    np.testing.assert_array_equal(m0, m1)  # the mean is the learned one
    phi = same.kernel_features(near)
    want = np.sqrt(s0[:5] ** 2 + (0.5 * same.intensity_ * phi) ** 2)
    np.testing.assert_allclose(s1[:5], want, rtol=1e-12)
    np.testing.assert_allclose(s1[5:], s0[5:], rtol=1e-12)  # away from it: only the floor
    assert wide.transfer(far).instance_spread == 0.5
    negative = VoxelKernelField(instance_spread=-0.1)  # stored, checked by fit
    with pytest.raises(ValueError, match="^instance_spread"):
        negative.fit(data.centers_m, data.X_m, data.d)


def test_voxel_weight_scales_the_template_and_is_learned_through() -> None:
    field, data = _fit(ISSUE_CASE, seed=8)
    params = field.to_params()
    half = VoxelKernelField.from_params(params, data.centers_m[::2])
    weighted = VoxelKernelField.from_params(params, data.centers_m[::2], voxel_weight=2.0)
    X = data.X_m
    np.testing.assert_allclose(weighted.kernel_features(X), 2.0 * half.kernel_features(X))
    b = field.offset_
    np.testing.assert_allclose(weighted.predict(X) - b, 2.0 * (half.predict(X) - b))
    # fitting the shape with a weight finds the same shape and A absorbs the weight
    # (up to the weak prior on A, which does not scale with it)
    data2 = sample_passes(ISSUE_CASE, np.random.default_rng(8))
    heavy = VoxelKernelField(voxel_weight=2.0).fit(data2.centers_m, data2.X_m, data2.d)
    assert heavy.length_scales_m == pytest.approx(field.length_scales_m, rel=1e-3)
    assert heavy.intensity_ == pytest.approx(field.intensity_ / 2.0, rel=1e-3)
    np.testing.assert_allclose(heavy.predict(X), field.predict(X), rtol=1e-3, atol=1e-6)
    zero = VoxelKernelField(voxel_weight=0.0)  # stored, checked by fit
    with pytest.raises(ValueError, match="^voxel_weight"):
        zero.fit(data2.centers_m, data2.X_m, data2.d)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("prior_precision", (np.nan, 1e-2)),
        ("prior_precision", (1e-2, 0.0)),
        ("prior_mean", (np.nan, 0.0)),
        ("prior_mean", (0.0, np.inf)),
        ("prior_noise_var", np.nan),
        ("prior_noise_var", 0.0),
        ("prior_noise_dof", np.nan),
        ("prior_noise_dof", -1.0),
    ],
)
def test_priors_must_be_finite_and_in_range(field, value) -> None:
    from dfm2.disturbance import KernelFieldConfig

    with pytest.raises(ValueError, match=f"^{field}:"):
        KernelFieldConfig(**{field: value})


def test_score_on_a_constant_signal_is_defined_not_minus_1e30() -> None:
    from dfm2.disturbance import VoxelKernelField

    rng = np.random.default_rng(1)
    X, centers = rng.uniform(-2, 2, (200, 3)), np.zeros((5, 3))
    d = 0.3 * np.exp(-np.sum(X**2, axis=1) / 2) + rng.normal(0, 0.01, 200)
    field = VoxelKernelField().fit(centers, X, d)
    assert 0.9 < field.score(X, d) <= 1.0
    for constant in (0.1, 0.3, 0.0):  # 0.1 repeated has a float variance of ~1e-33
        assert field.score(X, np.full(200, constant)) == 0.0
