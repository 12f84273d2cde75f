"""Signals ν(t): values against NumPy, input errors, registry."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from dfm2.monitor import (
    SIGNALS,
    CovarianceTraceSignal,
    Signal,
    TrackingErrorSignal,
    evaluate_signal,
    make_signal,
    register_signal,
)


def test_tracking_error_matches_numpy() -> None:
    rng = np.random.default_rng(1)
    x_obs = rng.normal(size=(50, 3))
    x_ref = rng.normal(size=(50, 3))
    nu = TrackingErrorSignal().evaluate(x_obs=x_obs, x_ref=x_ref)
    expected = np.sqrt(((x_obs - x_ref) ** 2).sum(axis=1))
    assert nu.shape == (50,)
    assert nu.dtype == np.float64
    np.testing.assert_allclose(nu, expected, rtol=1e-12)


def test_tracking_error_single_point_is_batch_of_one() -> None:
    nu = TrackingErrorSignal().evaluate(x_obs=[1.0, 2.0, 2.0], x_ref=[0.0, 0.0, 0.0])
    np.testing.assert_allclose(nu, [3.0])


@pytest.mark.parametrize(
    ("x_obs", "x_ref", "bad"),
    [
        (np.zeros((4, 2)), np.zeros((4, 3)), "x_obs"),
        (np.zeros((4, 3)), np.zeros((5, 3)), "x_ref"),
        (np.array([[0.0, np.nan, 0.0]]), np.zeros((1, 3)), "x_obs"),
        (np.zeros((1, 3)), np.array([[np.inf, 0.0, 0.0]]), "x_ref"),
        (np.zeros((2, 3, 1)), np.zeros((2, 3)), "x_obs"),
    ],
)
def test_tracking_error_bad_input_names_argument(x_obs, x_ref, bad) -> None:
    with pytest.raises(ValueError, match=f"^{bad}"):
        TrackingErrorSignal().evaluate(x_obs=x_obs, x_ref=x_ref)


def _random_cov(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    a = rng.normal(size=(n, k, k))
    return a @ np.transpose(a, (0, 2, 1)) + 1e-3 * np.eye(k)


def test_cov_trace_matches_numpy_full_and_position_block() -> None:
    rng = np.random.default_rng(2)
    cov = _random_cov(rng, 20, 6)
    full = CovarianceTraceSignal().evaluate(cov_pose=cov)
    pos = CovarianceTraceSignal(position_only=True).evaluate(cov_pose=cov)
    np.testing.assert_allclose(full, np.trace(cov, axis1=1, axis2=2), rtol=1e-12)
    np.testing.assert_allclose(pos, np.trace(cov[:, :3, :3], axis1=1, axis2=2), rtol=1e-12)
    assert np.all(pos < full)


def test_cov_trace_single_matrix_and_other_sizes() -> None:
    np.testing.assert_allclose(
        CovarianceTraceSignal().evaluate(cov_pose=np.diag([1.0, 2.0])), [3.0]
    )
    cov = _random_cov(np.random.default_rng(3), 4, 3)
    np.testing.assert_allclose(
        CovarianceTraceSignal().evaluate(cov_pose=cov), np.trace(cov, axis1=1, axis2=2)
    )


@pytest.mark.parametrize(
    ("cov", "position_only", "match"),
    [
        (np.zeros((3, 6, 5)), False, "square"),
        (np.zeros((6,)), False, "shape"),
        (np.zeros((2, 2, 6, 6)), False, "shape"),
        (np.full((2, 6, 6), np.nan), False, "non-finite"),
        (np.zeros((2, 3, 3)), True, "6×6"),
        (-np.eye(6)[None], False, "negative"),
        ([["a", "b"], ["c", "d"]], False, "float"),
    ],
)
def test_cov_trace_bad_input_names_argument(cov, position_only, match) -> None:
    with pytest.raises(ValueError, match=f"^cov_pose:.*{match}"):
        CovarianceTraceSignal(position_only=position_only).evaluate(cov_pose=cov)


def test_signal_metadata_and_protocol() -> None:
    for signal in (TrackingErrorSignal(), CovarianceTraceSignal(position_only=True)):
        assert isinstance(signal, Signal)
    assert TrackingErrorSignal().unit == "m"
    assert CovarianceTraceSignal(position_only=True).unit == "m²"
    assert TrackingErrorSignal().inputs == ("x_obs", "x_ref")


def test_registry_builds_by_name_and_rejects_unknown() -> None:
    assert isinstance(make_signal("tracking_error"), TrackingErrorSignal)
    assert make_signal("cov_trace", position_only=True).position_only
    with pytest.raises(ValueError, match="^name: unknown signal 'nope'"):
        make_signal("nope")
    with pytest.raises(ValueError, match="^name: signal 'cov_trace' is already registered"):
        register_signal("cov_trace", CovarianceTraceSignal)


@dataclass(frozen=True)
class _SpeedError:
    name: str = "test_speed_error"
    unit: str = "m/s"
    inputs: tuple[str, ...] = ("v_obs_mps", "v_ref_mps")

    def evaluate(self, *, v_obs_mps, v_ref_mps) -> np.ndarray:
        return np.linalg.norm(np.asarray(v_obs_mps) - np.asarray(v_ref_mps), axis=1)


def test_user_signal_registers_and_evaluates_from_observation_dict() -> None:
    register_signal("test_speed_error", _SpeedError)
    try:
        signal = make_signal("test_speed_error")
        obs = {"v_obs_mps": np.ones((2, 3)), "v_ref_mps": np.zeros((2, 3)), "extra": 1}
        np.testing.assert_allclose(evaluate_signal(signal, obs), np.sqrt(3.0) * np.ones(2))
        with pytest.raises(ValueError, match="^v_ref_mps: required by signal"):
            evaluate_signal(signal, {"v_obs_mps": np.ones((2, 3))})
    finally:
        SIGNALS.pop("test_speed_error")
