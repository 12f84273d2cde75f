"""Per-class shape priors fix ℓ for a class and pool fitted fields."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.disturbance import ShapePrior, ShapePriorTable, VoxelKernelField
from dfm2.eval.characterise.synthetic import SyntheticFanConfig, sample_passes


def test_prior_fixes_shape_of_new_fields_and_pools_fits() -> None:
    cfg = SyntheticFanConfig(intensity=0.06, noise_std=0.02)
    table = ShapePriorTable()
    assert table.make_field("Fan").fixed_length_scales_m is None  # no prior yet: free shape
    fits = []
    for seed in (1, 2):
        data = sample_passes(cfg, np.random.default_rng(seed))
        field = table.make_field("fan") if not fits else VoxelKernelField()
        field.fit(data.centers_m, data.X_m, data.d)
        fits.append(field)
        table.observe("  FAN ", field)
    prior = table.get("fan")
    assert prior is not None and prior.n_fields == 2
    expected = np.exp(np.mean(np.log([f.length_scales_m for f in fits]), axis=0))
    np.testing.assert_allclose(prior.length_scales_m, expected)
    assert table.make_field("fan").fixed_length_scales_m == prior.length_scales_m
    assert "fan" in table and "vent" not in table


def test_round_trip_and_bad_values() -> None:
    table = ShapePriorTable({"ceiling vent": ShapePrior(0.5, 2.0)})
    again = ShapePriorTable.from_dict(table.to_dict())
    assert again.get("ceiling vent") == ShapePrior(0.5, 2.0)
    with pytest.raises(ValueError, match="^length_scale_z_m:"):
        ShapePrior(0.5, 0.0)
    with pytest.raises(ValueError, match="shape prior 'x'"):
        ShapePriorTable.from_dict({"x": {"length_scale_xy_m": 1.0}})
    with pytest.raises(ValueError, match="^label:"):
        table.get("   ")
