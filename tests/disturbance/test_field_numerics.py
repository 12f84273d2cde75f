"""VoxelKernelField numerics: unit-free fits, refused magnitudes, constant signals,
the posterior's noise floor, and predict's bounded memory (chunked tree search)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from dfm2.disturbance import KernelFieldConfig, VoxelKernelField
from dfm2.disturbance import kernel as kernel_module
from dfm2.disturbance.kernel import KernelTemplate, anisotropic_kernel_sum
from dfm2.disturbance.posterior import NOISE_VAR_FLOOR_REL, IntensityPosterior
from dfm2.eval.characterise.synthetic import SyntheticFanConfig, sample_passes

DATA = sample_passes(SyntheticFanConfig(), np.random.default_rng(3))


def _fit(scale: float) -> VoxelKernelField:
    """The fan's samples in a unit ``scale`` times smaller, with the prior's own
    signal-unit constant (s0², signal units²) converted alike."""
    cfg = KernelFieldConfig(prior_noise_var=KernelFieldConfig().prior_noise_var * scale**2)
    return VoxelKernelField(cfg).fit(DATA.centers_m, DATA.X_m, DATA.d * scale)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("scale", [1e-90, 1e-6, 1e-3, 1e3, 1e6, 1e90])
def test_fit_is_unit_free(scale: float) -> None:
    """Same length scales; A, b, predictions ∝ scale; σ_n², Σ_w ∝ scale²."""
    ref, field = _fit(1.0), _fit(scale)
    np.testing.assert_allclose(field.length_scales_m, ref.length_scales_m, rtol=1e-9)
    np.testing.assert_allclose(field.weight_mean_, ref.weight_mean_ * scale, rtol=1e-9)
    np.testing.assert_allclose(field.weight_cov_, ref.weight_cov_ * scale**2, rtol=1e-9)
    assert field.noise_var_ == pytest.approx(ref.noise_var_ * scale**2, rel=1e-9, abs=0)
    X = np.random.default_rng(4).uniform(-2.0, 2.0, (50, 3)) + [0.5, 0.0, 1.5]
    mean, std = field.predict(X, return_std=True)
    ref_mean, ref_std = ref.predict(X, return_std=True)
    np.testing.assert_allclose(mean, ref_mean * scale, rtol=1e-9)
    np.testing.assert_allclose(std, ref_std * scale, rtol=1e-9)
    assert field.score(DATA.X_m, DATA.d * scale) == pytest.approx(ref.score(DATA.X_m, DATA.d))


@pytest.mark.parametrize("scale", [1e-300, 1e-200, 1e-101, 1e101, 1e200, 1e300])
def test_magnitudes_whose_squares_do_not_fit_a_float_are_refused(scale: float) -> None:
    message = r"^d: largest magnitude .* outside \[1e-100, 1e\+100\]"
    with pytest.raises(ValueError, match=message):
        VoxelKernelField().fit(DATA.centers_m, DATA.X_m, DATA.d * scale)
    field = _fit(1.0)
    before = field.to_params()
    with pytest.raises(ValueError, match=message):
        field.partial_fit(DATA.X_m, DATA.d * scale)
    assert field.to_params() == before  # nothing was added
    with pytest.raises(ValueError, match=message):
        field.score(DATA.X_m, DATA.d * scale)


def test_an_all_zero_signal_is_not_a_magnitude_error() -> None:
    field = VoxelKernelField(fixed_length_scales_m=(0.7, 0.4))
    field.fit(DATA.centers_m, DATA.X_m, np.zeros(len(DATA.d)))
    assert field.intensity_ == 0.0 and field.offset_ == 0.0


@pytest.mark.parametrize("level", [0.1, 3.0, 1e-7, 1e7])
def test_a_signal_constant_up_to_rounding_cannot_give_a_shape(level: float) -> None:
    jitter = np.resize([0.0, 1.0, -1.0, 2.0], len(DATA.d)) * np.spacing(level)
    with pytest.raises(ValueError, match=r"^d: is constant \(to within 1e-9"):
        VoxelKernelField().fit(DATA.centers_m, DATA.X_m, level + jitter)


def test_score_on_a_constant_up_to_rounding_is_zero_or_one() -> None:
    fitted = _fit(1.0)
    jitter = np.resize([0.0, 1.0, -1.0], len(DATA.d)) * np.spacing(0.1)
    assert fitted.score(DATA.X_m, 0.1 + jitter) == 0.0  # the fan's prediction is not flat
    # samples far outside the kernel's support: the prediction is the floor b, which a
    # negligible prior leaves at the constant (to ~1e-15): R² is defined as 1
    far = DATA.X_m + [100.0, 0.0, 0.0]
    flat = VoxelKernelField(
        KernelFieldConfig(prior_precision=(1e-12, 1e-12)), fixed_length_scales_m=(0.7, 0.4)
    ).fit(DATA.centers_m, far, 0.1 + jitter)
    assert flat.score(far, 0.1 + jitter) == 1.0
    assert flat.score(far, np.full(len(far), 0.2)) == 0.0


@pytest.mark.parametrize("scale", [2.0**-40, 2.0**-20, 2.0**20, 2.0**40])
def test_noise_floor_is_in_the_priors_unit(scale: float) -> None:
    """ν0 = 0 and a noise-free line: σ_n² is ~0, floored at 1e-12 s0². Scaled by a
    power of two every step rounds alike, so σ_n² must scale by exactly scale²: an
    absolute floor (1e-12 signal units²) would hold it up at small scales."""

    def noise_var(k: float) -> float:
        phi = np.linspace(0.0, 1.0, 30)
        post = IntensityPosterior()
        post.add(phi, k * (0.5 * phi + 0.1))
        return post.solve((1e-12, 1e-12), (0.0, 0.0), 1e-4 * k**2, 0.0)[2]

    ref = noise_var(1.0)
    assert NOISE_VAR_FLOOR_REL * 1e-4 <= ref < 1e-14  # ~0: floor or rounding
    assert noise_var(scale) == pytest.approx(ref * scale**2, rel=1e-12, abs=0)


# ------------------------------------------------------- predict's bounded memory
def _tree_case() -> tuple[KernelTemplate, np.ndarray]:
    rng = np.random.default_rng(11)
    C = rng.uniform(-1.0, 1.0, (300, 3)) * [2.0, 1.0, 0.5]
    X = rng.uniform(-3.0, 3.0, (400, 3))
    return KernelTemplate(C, (0.6, 0.35)), X


def test_chunked_tree_search_equals_one_pass_and_keeps_to_its_budget(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    template, X = _tree_case()
    monkeypatch.setattr(kernel_module, "_DENSE_PAIRS_MAX", 0)  # the tree path, always
    one_pass = template(X)  # the default budget: one chunk here
    found: list[int] = []

    class CountingTree(cKDTree):
        def sparse_distance_matrix(self, *args: object, **kw: object) -> object:
            pairs = super().sparse_distance_matrix(*args, **kw)
            found.append(len(pairs))
            return pairs

    budget = 2_000
    monkeypatch.setattr(kernel_module, "_TREE_PAIRS_MAX", budget)
    monkeypatch.setattr(kernel_module, "cKDTree", CountingTree)
    chunked = template(X)
    assert len(found) > 10  # it did split (≈ 20 000 pairs in all, 33 chunks)
    assert max(found) <= budget  # each pair list within the budget
    np.testing.assert_allclose(chunked, one_pass, rtol=1e-12, atol=1e-15)
    reference = anisotropic_kernel_sum(X, template.centers_m, template.length_scales_m)
    np.testing.assert_allclose(chunked, reference, rtol=1e-12, atol=1e-15)


def test_chunked_predict_equals_unchunked(monkeypatch: pytest.MonkeyPatch) -> None:
    field = _fit(1.0).transfer(_tree_case()[0].centers_m)
    X = _tree_case()[1]
    monkeypatch.setattr(kernel_module, "_DENSE_PAIRS_MAX", 0)
    mean, std = field.predict(X, return_std=True)
    monkeypatch.setattr(kernel_module, "_TREE_PAIRS_MAX", 500)
    mean_c, std_c = field.predict(X, return_std=True)
    np.testing.assert_allclose(mean_c, mean, rtol=1e-12)
    np.testing.assert_allclose(std_c, std, rtol=1e-12)


@given(st.lists(st.integers(0, 50), max_size=60), st.integers(1, 120))
def test_chunks_cover_the_points_in_order_within_the_budget(counts: list[int], budget: int) -> None:
    per_point = np.array(counts, dtype=np.int64)
    parts = kernel_module._chunks(per_point, budget)
    assert [i for p in parts for i in range(len(per_point))[p]] == list(range(len(per_point)))
    for p in parts:
        assert per_point[p].sum() <= budget or p.stop - p.start == 1
    if per_point.sum() <= budget and len(per_point):
        assert parts == [slice(0, len(per_point))]  # one pass: the unchunked call
