"""VoxelKernelField follows scikit-learn's estimator contract: parameters stored as
given and checked by fit, get_params / set_params / clone, learned values ending in
``_``, and NotFittedError (a ValueError, an AttributeError and sklearn's) before fit."""

from __future__ import annotations

import numpy as np
import pytest
import sklearn.exceptions
from sklearn.base import clone
from sklearn.utils.validation import check_is_fitted

from dfm2.disturbance import KernelFieldConfig, NotFittedError, VoxelKernelField
from dfm2.disturbance.kernel import anisotropic_kernel_sum

PARAMS = {"config", "fixed_length_scales_m", "instance_spread", "voxel_weight"}


@pytest.fixture
def data() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A small plume: 6 voxels in a column, 40 samples around it, 1 cm noise."""
    rng = np.random.default_rng(21)
    C = np.column_stack([np.zeros(6), np.zeros(6), np.linspace(1.0, 2.0, 6)])
    X = rng.uniform([-2.0, -2.0, 0.5], [2.0, 2.0, 2.5], size=(40, 3))
    d = 0.05 + 0.3 * anisotropic_kernel_sum(X, C, (0.6, 0.4)) + rng.normal(0, 0.01, 40)
    return C, X, d


def test_constructor_stores_exactly_its_arguments() -> None:
    cfg = KernelFieldConfig(cutoff_sigmas=3.0)
    ls = [0.5, 0.3]  # a list: stored as given, not converted
    field = VoxelKernelField(cfg, fixed_length_scales_m=ls, instance_spread=0.2, voxel_weight=2)
    assert set(vars(field)) == PARAMS  # no derived or learned state before fit
    params = field.get_params()
    assert params == {
        "config": cfg,
        "fixed_length_scales_m": ls,
        "instance_spread": 0.2,
        "voxel_weight": 2,
    }
    assert params["config"] is cfg and params["fixed_length_scales_m"] is ls
    assert field.get_params(deep=True) == field.get_params(deep=False)  # nothing nested
    assert VoxelKernelField().get_params()["config"] is None  # the default is not resolved


def test_set_params_round_trip_returns_self_and_changes_the_fit(data) -> None:
    C, X, d = data
    source = VoxelKernelField(fixed_length_scales_m=(0.6, 0.4), voxel_weight=2.0)
    target = VoxelKernelField()
    assert target.set_params(**source.get_params()) is target
    assert target.get_params() == source.get_params()
    np.testing.assert_array_equal(target.fit(C, X, d).predict(X), source.fit(C, X, d).predict(X))
    assert target.set_params() is target  # nothing to set: still self
    target.set_params(fixed_length_scales_m=(1.5, 1.0)).fit(C, X, d)
    assert target.length_scales_m == (1.5, 1.0)


def test_set_params_refuses_unknown_names_and_changes_nothing() -> None:
    field = VoxelKernelField(instance_spread=0.1)
    with pytest.raises(ValueError, match=r"^set_params: unknown parameter\(s\) \['bogus', 'ls'\]"):
        field.set_params(instance_spread=0.9, ls=(1.0, 1.0), bogus=1)
    assert field.get_params()["instance_spread"] == 0.1  # not half applied
    with pytest.raises(ValueError, match="config__cutoff_sigmas"):
        field.set_params(config__cutoff_sigmas=3.0)  # the config is not an estimator


def test_clone_is_unfitted_with_equal_params_and_refits_identically(data) -> None:
    C, X, d = data
    cfg = KernelFieldConfig(length_scale_bounds_m=(0.1, 3.0))
    field = VoxelKernelField(cfg, instance_spread=0.3, voxel_weight=1.5).fit(C, X, d)
    twin = clone(field)
    assert twin is not field and type(twin) is VoxelKernelField
    assert twin.get_params() == field.get_params()
    assert not twin.is_fitted and set(vars(twin)) == PARAMS
    with pytest.raises(NotFittedError):
        twin.predict(X)
    twin.fit(C, X, d)
    np.testing.assert_array_equal(twin.predict(X, return_std=True), field.predict(X, True))
    assert field.is_fitted  # the source is untouched


def test_learned_attributes_end_in_underscore(data) -> None:
    field = VoxelKernelField().fit(*data)
    public = {k for k in vars(field) if not k.startswith("_")} - PARAMS
    assert public >= {"centers_", "config_", "length_scale_xy_", "length_scale_z_"}
    assert all(k.endswith("_") for k in public), public
    assert field.config is None and field.config_ == KernelFieldConfig()


@pytest.mark.parametrize(
    ("params", "name"),
    [
        ({"fixed_length_scales_m": (0.5, -1.0)}, "fixed_length_scales_m"),
        ({"fixed_length_scales_m": (0.5, 0.4, 0.3)}, "fixed_length_scales_m"),
        ({"fixed_length_scales_m": "wide"}, "fixed_length_scales_m"),
        ({"instance_spread": -0.1}, "instance_spread"),
        ({"instance_spread": float("nan")}, "instance_spread"),
        ({"voxel_weight": 0.0}, "voxel_weight"),
        ({"voxel_weight": "heavy"}, "voxel_weight"),
        ({"voxel_weight": None}, "voxel_weight"),
        ({"config": {"cutoff_sigmas": 3.0}}, "config"),
    ],
    ids=[
        "ls-negative",
        "ls-three",
        "ls-text",
        "spread-neg",
        "spread-nan",
        "w-zero",
        "w-text",
        "w-none",
        "config-dict",
    ],
)
def test_bad_value_is_stored_by_the_constructor_and_refused_by_fit(data, params, name) -> None:
    C, X, d = data
    field = VoxelKernelField(**params)  # no error here: the constructor only stores
    assert field.get_params()[name] is params[name]
    with pytest.raises(ValueError, match=rf"^{name}:"):
        field.fit(C, X, d)
    assert not field.is_fitted
    starter = VoxelKernelField(fixed_length_scales_m=(0.6, 0.4)).set_params(**params)
    with pytest.raises(ValueError, match=rf"^{name}:"):
        starter.partial_fit(X, d, centers=C)
    assert not starter.is_fitted
    late = VoxelKernelField().fit(C, X, d).set_params(**params)  # accepted, checked on use
    if name in ("instance_spread", "voxel_weight"):  # the two that predict reads
        with pytest.raises(ValueError, match=rf"^{name}:"):
            late.predict(X, return_std=True)


def test_params_read_by_predict_apply_without_refit_but_config_needs_one(data) -> None:
    C, X, d = data
    mean0, std0 = VoxelKernelField().fit(C, X, d).predict(X, return_std=True)
    field = VoxelKernelField().fit(C, X, d)  # posterior not yet summarised
    field.set_params(config=KernelFieldConfig(prior_precision=(100.0, 100.0)))
    np.testing.assert_array_equal(field.predict(X, return_std=True), (mean0, std0))  # fitted one
    assert field.to_params().config == VoxelKernelField().fit(C, X, d).to_params().config
    field.set_params(instance_spread=0.5)
    mean1, std1 = field.predict(X, return_std=True)
    np.testing.assert_array_equal(mean1, mean0)
    assert np.all(std1 >= std0) and np.any(std1 > std0)


UNFITTED_CALLS = {
    "predict": lambda f, X, d: f.predict(X),
    "predict_std": lambda f, X, d: f.predict(X, return_std=True),
    "kernel_features": lambda f, X, d: f.kernel_features(X),
    "score": lambda f, X, d: f.score(X, d),
    "transfer": lambda f, X, d: f.transfer(X),
    "to_params": lambda f, X, d: f.to_params(),
    "partial_fit": lambda f, X, d: f.partial_fit(X, d),
    "length_scales_m": lambda f, X, d: f.length_scales_m,
    "weight_mean_": lambda f, X, d: f.weight_mean_,
    "intensity_": lambda f, X, d: f.intensity_,
    "n_samples_": lambda f, X, d: f.n_samples_,
}


@pytest.mark.parametrize("call", UNFITTED_CALLS.values(), ids=UNFITTED_CALLS.keys())
def test_reading_learned_state_before_fit_raises_not_fitted(data, call) -> None:
    _, X, d = data
    field = VoxelKernelField()
    with pytest.raises(NotFittedError, match=r"^VoxelKernelField is not fitted: call fit\("):
        call(field, X, d)
    for caught in (ValueError, AttributeError, sklearn.exceptions.NotFittedError):
        try:
            call(field, X, d)
        except caught as exc:
            assert isinstance(exc, NotFittedError)
        else:  # pragma: no cover - the call above raised
            pytest.fail("no error")


def test_sklearn_sees_the_fitted_state(data) -> None:
    field = VoxelKernelField()
    assert not hasattr(field, "intensity_")  # an AttributeError, as sklearn expects
    with pytest.raises(sklearn.exceptions.NotFittedError):
        check_is_fitted(field)
    field.fit(*data)
    check_is_fitted(field)
    assert hasattr(field, "intensity_")


def test_partial_fit_with_bad_samples_leaves_an_unfitted_field_unfitted(data) -> None:
    C, X, d = data
    field = VoxelKernelField(fixed_length_scales_m=(0.6, 0.4))
    with pytest.raises(ValueError, match="^d:"):
        field.partial_fit(X, d[:-1], centers=C)
    assert not field.is_fitted  # nothing half-made
    with pytest.raises(NotFittedError):
        field.predict(X)
