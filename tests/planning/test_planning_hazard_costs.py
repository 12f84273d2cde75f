"""Hazard cost terms: values, floors, shapes and input checks."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.disturbance import VoxelKernelField
from dfm2.eval.characterise.synthetic import SyntheticFanConfig, sample_passes
from dfm2.planning import (
    FieldHazardCost,
    GaussianHazardCost,
    HazardCost,
    SphereKeepOutCost,
    SumCost,
)


@pytest.fixture(scope="module")
def fan() -> VoxelKernelField:
    data = sample_passes(SyntheticFanConfig(), np.random.default_rng(0))
    return VoxelKernelField().fit(data.centers_m, data.X_m, data.d)


def _grid(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform([-3, -3, 0], [3, 3, 3], size=(7, 11, 3))  # (P, T, 3)


def test_field_cost_is_mu_plus_kappa_sigma_above_each_floor(fan: VoxelKernelField) -> None:
    other = fan.transfer(fan.centers_ + [1.5, 0.0, 0.0])
    X = _grid(np.random.default_rng(1))
    kappa = 2.0
    cost = FieldHazardCost([fan, other], kappa=kappa).cost(X)
    assert cost.shape == (7, 11) and np.all(cost >= 0)
    expect = np.zeros(X.shape[:2])
    for f in (fan, other):
        mu, sd = f.predict(X.reshape(-1, 3), return_std=True)
        floor = f.offset_ + kappa * np.sqrt(f.noise_var_ + f.weight_cov_[1, 1])
        expect += np.maximum(mu + kappa * sd - floor, 0.0).reshape(7, 11)
    np.testing.assert_allclose(cost, expect)
    raw = FieldHazardCost([fan], kappa=kappa, baseline=False).cost(X)
    mu, sd = fan.predict(X.reshape(-1, 3), return_std=True)
    np.testing.assert_allclose(raw, np.maximum(mu + kappa * sd, 0).reshape(7, 11))


def test_field_cost_is_zero_away_from_the_hazard_only_with_the_floor_removed(
    fan: VoxelKernelField,
) -> None:
    far = np.array([[20.0, 20.0, 1.0], [-15.0, 3.0, 2.0]])
    np.testing.assert_allclose(FieldHazardCost([fan]).cost(far), 0.0, atol=1e-12)
    assert np.all(FieldHazardCost([fan], baseline=False).cost(far) > fan.offset_)
    near = fan.centers_.mean(axis=0) + [0.5, 0.0, 0.0]
    assert FieldHazardCost([fan]).cost(near[None])[0] > 0.3
    np.testing.assert_allclose(FieldHazardCost([]).cost(far), 0.0)


@pytest.mark.parametrize("baseline", [True, False])
def test_fields_out_of_reach_are_skipped_without_changing_the_cost(
    fan: VoxelKernelField, baseline: bool
) -> None:
    """Each field is evaluated only inside its support box; the result equals
    predicting every field at every point."""
    fields = [fan.transfer(fan.centers_ + [4.0 * i, 3.0 * (i % 2), 0.0]) for i in range(6)]
    X = np.random.default_rng(5).uniform([-4, -4, 0], [12, 6, 3], size=(40, 30, 3))
    cost = FieldHazardCost(fields, kappa=1.5, baseline=baseline).cost(X)
    expect = np.zeros(X.shape[:2])
    for f in fields:
        mu, sd = f.predict(X.reshape(-1, 3), return_std=True)
        excess = mu + 1.5 * sd
        if baseline:
            excess -= f.offset_ + 1.5 * np.sqrt(f.noise_var_ + f.weight_cov_[1, 1])
        expect += np.maximum(excess, 0.0).reshape(X.shape[:2])
    np.testing.assert_allclose(cost, expect, rtol=1e-12, atol=1e-15)
    lo, hi = fields[0].support_box_m
    alone = FieldHazardCost(fields[:1], baseline=baseline)
    far = X.reshape(-1, 3)[np.any((X.reshape(-1, 3) < lo) | (X.reshape(-1, 3) > hi), axis=1)]
    assert len(far) and np.all(alone.cost(far) == alone.cost(far[:1])[0])


def test_field_cost_follows_online_updates(fan: VoxelKernelField) -> None:
    f = fan.transfer(fan.centers_)
    cost = FieldHazardCost([f])
    x = f.centers_.mean(axis=0)[None] + [0.5, 0.0, 0.0]
    before = cost.cost(x)[0]
    f.partial_fit(np.repeat(x, 30, axis=0), np.full(30, 3.0 * before))  # much stronger
    assert cost.cost(x)[0] > before + 0.5


def test_sphere_keep_out_cost_inside_only_deeper_is_dearer() -> None:
    s = SphereKeepOutCost([[0.0, 0.0, 1.0], [5.0, 0.0, 1.0]], [1.0, 2.0], inside_cost=10.0)
    X = np.array([[[0.0, 0.0, 1.0], [0.5, 0.0, 1.0], [1.01, 0.0, 1.0], [4.0, 0.0, 1.0]]])
    c = s.cost(X)
    assert c.shape == (1, 4)
    np.testing.assert_allclose(c, [[20.0, 15.0, 0.0, 15.0]])
    hard = SphereKeepOutCost([[0.0, 0.0, 1.0]], 1.0, inside_cost=np.inf)
    assert hard.cost(X)[0].tolist() == [np.inf, np.inf, 0.0, 0.0]
    assert SphereKeepOutCost(np.zeros((0, 3)), 1.0).cost(X).tolist() == [[0.0] * 4]


def test_gaussian_cost_matches_its_formula() -> None:
    centers = np.array([[0.0, 0.0, 1.0], [2.0, 1.0, 1.5]])
    g = GaussianHazardCost(centers, [0.5, 1.0], [3.0, 1.0])
    X = _grid(np.random.default_rng(2))
    expect = sum(
        w * np.exp(-0.5 * np.sum((X - c) ** 2, axis=-1) / s**2)
        for c, s, w in zip(centers, [0.5, 1.0], [3.0, 1.0], strict=True)
    )
    np.testing.assert_allclose(g.cost(X), expect)


def test_sum_cost_adds_weighted_terms_and_all_satisfy_the_protocol(fan: VoxelKernelField) -> None:
    g = GaussianHazardCost([[0.0, 0.0, 1.0]], 1.0)
    s = SphereKeepOutCost([[1.0, 0.0, 1.0]], 0.5, inside_cost=np.inf)
    f = FieldHazardCost([fan])
    total = SumCost([g, s, f], [2.0, 1.0, 0.5])
    X = _grid(np.random.default_rng(3))
    np.testing.assert_allclose(total.cost(X), 2 * g.cost(X) + s.cost(X) + 0.5 * f.cost(X))
    # a zero weight drops a term entirely (no 0·inf = NaN)
    assert np.isfinite(SumCost([g, s], [1.0, 0.0]).cost(np.array([[1.0, 0.0, 1.0]]))).all()
    for c in (g, s, f, total):
        assert isinstance(c, HazardCost)


def test_bad_inputs_raise_naming_the_argument(fan: VoxelKernelField) -> None:
    with pytest.raises(ValueError, match="fields"):
        FieldHazardCost([VoxelKernelField()])
    with pytest.raises(ValueError, match="kappa"):
        FieldHazardCost([fan], kappa=-1.0)
    with pytest.raises(ValueError, match="radii_m"):
        SphereKeepOutCost([[0, 0, 0], [1, 1, 1]], [1.0, -1.0])
    with pytest.raises(ValueError, match="radii_m"):
        SphereKeepOutCost([[0, 0, 0]], [1.0, 2.0])
    with pytest.raises(ValueError, match="centers_m"):
        SphereKeepOutCost([[0, 0]], 1.0)
    with pytest.raises(ValueError, match="inside_cost"):
        SphereKeepOutCost([[0, 0, 0]], 1.0, inside_cost=float("nan"))
    with pytest.raises(ValueError, match="sigma_m"):
        GaussianHazardCost([[0, 0, 0]], 0.0)
    with pytest.raises(ValueError, match="weight"):
        GaussianHazardCost([[0, 0, 0]], 1.0, weight=-1.0)
    with pytest.raises(ValueError, match="costs"):
        SumCost([object()])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="weights"):
        SumCost([GaussianHazardCost([[0, 0, 0]], 1.0)], [1.0, 2.0])
    with pytest.raises(ValueError, match="points"):
        GaussianHazardCost([[0, 0, 0]], 1.0).cost(np.zeros((4, 2)))
