"""Calibration θ = max(median + k·1.4826·MAD, Q_q + m·1.4826·MAD): values, robustness, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dfm2.monitor import Calibration, CalibrationConfig, calibrate

# ν = 1..21: median 11; |ν − 11| = 0, 1, 1, 2, 2, ..., 10, 10 → MAD = 5 (11th of 21).
# σ_MAD = 1.4826 · 5 = 7.413.  Q_0.99 (linear) at position 0.99·20 = 19.8 → 20.8.
HAND_NU = np.arange(1.0, 22.0)
HAND_SIGMA = 7.413


def test_rule_matches_hand_computation_mad_term() -> None:
    cal = calibrate(HAND_NU)  # k = 6, q = 0.99, m = 1
    assert cal.median == 11.0
    assert cal.mad_sigma == pytest.approx(HAND_SIGMA)
    assert cal.quantile_value == pytest.approx(20.8)
    # max(11 + 6·7.413 = 55.478, 20.8 + 7.413 = 28.213) = 55.478
    assert cal.threshold == pytest.approx(55.478)
    assert cal.n_samples == 21
    assert cal.max == 21.0
    assert cal.mean == pytest.approx(11.0)
    assert cal.std == pytest.approx(np.sqrt((21**2 - 1) / 12))


def test_rule_matches_hand_computation_quantile_floor() -> None:
    cal = calibrate(HAND_NU, CalibrationConfig(k_mad=1.0))
    # max(11 + 7.413 = 18.413, 20.8 + 7.413 = 28.213) = 28.213: the quantile floor binds.
    assert cal.threshold == pytest.approx(28.213)
    cal = calibrate(HAND_NU, CalibrationConfig(k_mad=1.0, quantile=0.5, margin_sigma=0.0))
    assert cal.threshold == pytest.approx(18.413)


def test_gaussian_noise_gives_median_plus_six_sigma() -> None:
    nu = np.random.default_rng(7).normal(0.05, 0.01, size=20_000)
    cal = calibrate(nu)
    assert cal.mad_sigma == pytest.approx(0.01, rel=0.03)
    assert cal.threshold == pytest.approx(0.05 + 6 * 0.01, rel=0.03)


def test_few_large_spikes_do_not_inflate_threshold() -> None:
    rng = np.random.default_rng(11)
    clean = rng.normal(0.05, 0.01, size=3000)
    spiky = clean.copy()
    spiky[rng.choice(3000, size=10, replace=False)] = 5.0  # 100× the nominal level
    theta_clean = calibrate(clean).threshold
    theta_spiky = calibrate(spiky).threshold
    assert theta_spiky == pytest.approx(theta_clean, rel=0.02)
    # ...while the non-robust statistics are visibly wrecked by the same spikes.
    assert calibrate(spiky).mean + 6 * calibrate(spiky).std > 3 * theta_clean


def test_quantised_signal_falls_back_to_std() -> None:
    nu = np.zeros(100)
    nu[:10] = 1.0  # more than half identical → MAD = 0
    cal = calibrate(nu)
    assert cal.mad_sigma == 0.0
    assert cal.scale == pytest.approx(0.3)
    assert cal.threshold == pytest.approx(max(0.0 + 6 * 0.3, 1.0 + 0.3))


@pytest.mark.parametrize(
    ("nu", "match"),
    [
        (np.ones(10), "at least 20"),
        (np.r_[np.ones(30), np.nan], "non-finite"),
        (np.r_[np.ones(30), np.inf], "non-finite"),
        (np.full(50, 0.07), "constant"),
        (np.full(50, 0.1), "constant"),  # its float std is 1.4e-17, not 0
        (np.full(64, 0.3), "constant"),
        (np.full(30, 123.456), "constant"),
        (np.full(40, 1e300), "constant"),  # its float std overflows
        (np.full(40, 1e-300), "constant"),
        (np.r_[np.full(49, 0.1), 0.1 * (1 + 1e-15)], "constant"),  # 5 ulps apart
        (np.r_[np.full(49, 3.0), 3.0 + 1e-12], "constant"),
        (np.ones((30, 2)), "1-D"),
        ("abc", "float"),
    ],
)
def test_bad_samples_raise_naming_nu_samples(nu, match) -> None:
    with pytest.raises(ValueError, match=f"^nu_samples:.*{match}"):
        calibrate(nu)


def test_a_signal_that_varies_at_all_is_calibrated() -> None:
    cal = calibrate(np.r_[np.full(49, 0.1), 0.1000001])
    assert 0.1 < cal.threshold < 0.1001


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"k_mad": 0.0}, "k_mad"),
        ({"k_mad": np.nan}, "k_mad"),
        ({"quantile": 0.0}, "quantile"),
        ({"quantile": 1.5}, "quantile"),
        ({"margin_sigma": -1.0}, "margin_sigma"),
        ({"min_samples": 1}, "min_samples"),
        ({"min_samples": 2.5}, "min_samples"),
        ({"min_threshold": -0.1}, "min_threshold"),
    ],
)
def test_bad_config_raises_naming_field(kwargs, name) -> None:
    with pytest.raises(ValueError, match=f"^{name}:"):
        CalibrationConfig(**kwargs)


def test_min_threshold_floors_a_noise_free_calibration() -> None:
    nu = np.random.default_rng(3).normal(0.004, 0.0005, 400).clip(0)  # a simulator's mm floor
    free = calibrate(nu)
    floored = calibrate(nu, CalibrationConfig(min_threshold=0.05))
    assert free.threshold < 0.01 and floored.threshold == 0.05
    assert floored.median == free.median  # only θ is floored, the statistics stay
    loud = calibrate(nu * 100, CalibrationConfig(min_threshold=0.05))
    assert loud.threshold == calibrate(nu * 100).threshold  # a real floor above θ_min wins


def test_min_samples_is_configurable() -> None:
    calibrate(np.arange(5.0), CalibrationConfig(min_samples=5))
    with pytest.raises(ValueError, match="^nu_samples: needs at least 6"):
        calibrate(np.arange(5.0), CalibrationConfig(min_samples=6))


def test_to_dict_is_json_and_round_trips() -> None:
    cal = calibrate(HAND_NU, CalibrationConfig(k_mad=4.0))
    data = json.loads(json.dumps(cal.to_dict()))
    assert data["config"]["k_mad"] == 4.0
    assert Calibration.from_dict(data) == cal
    with pytest.raises(ValueError, match="^data: missing key"):
        Calibration.from_dict({"threshold": 1.0})


@pytest.mark.filterwarnings("error")  # no overflow / underflow RuntimeWarning either
@pytest.mark.parametrize("scale", [1e-300, 1e-200, 1e-6, 1e6, 1e200, 1e300])
def test_calibration_is_unit_free(scale: float) -> None:
    """ν in another unit gives θ and every statistic in that unit (to rounding)."""
    rng = np.random.default_rng(5)
    for nu in (np.abs(rng.normal(0.05, 0.01, 500)), np.r_[np.zeros(90), np.ones(10)]):
        ref, cal = calibrate(nu), calibrate(nu * scale)
        for key in ("threshold", "median", "mad_sigma", "quantile_value", "mean", "std", "max"):
            assert getattr(cal, key) == pytest.approx(getattr(ref, key) * scale, rel=1e-12, abs=0)
        assert cal.scale == pytest.approx(ref.scale * scale, rel=1e-12, abs=0)


def test_mad_of_float_jitter_falls_back_to_std() -> None:
    """Most samples a few ulps around 0.1 (MAD ~ 1e-17, not 0): s is the std, not the
    jitter, so θ sits a noise σ above the spikes rather than 1e-17 above them."""
    jitter = 0.1 + np.array([0.0, 1.0, -1.0] * 20) * np.spacing(0.1)
    nu = np.r_[jitter, np.linspace(0.0, 0.5, 40)]
    cal = calibrate(nu)
    assert 0 < cal.mad_sigma < 1e-15
    assert cal.scale == cal.std == pytest.approx(float(np.std(nu)))
    q = float(np.quantile(nu, 0.99))
    assert cal.threshold == pytest.approx(max(cal.median + 6 * cal.std, q + cal.std))
    assert cal.threshold > q + 0.1
