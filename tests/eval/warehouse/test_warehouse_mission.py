"""MissionRecord's disturbance integrals: excess over θ vs the raw tracking error."""

import numpy as np
import pytest

from dfm2.eval.warehouse.mission import MissionRecord
from dfm2.sim.drone.episode import EpisodeResult


def _record(nu: list[float], theta: float) -> MissionRecord:
    n = len(nu)
    result = EpisodeResult("goal", 0.5 * (n - 1), 1.0, None, 1.0, 0.0, "test")
    return MissionRecord(
        t_s=0.5 * np.arange(n),
        position_m=np.zeros((n, 3)),
        nu_m=np.asarray(nu, dtype=float),
        result=result,
        theta_m=theta,
    )


def test_cum_disturbance_counts_only_the_excess_over_theta() -> None:
    rec = _record([0.0, 0.05, 0.1, 0.6, 1.1, 0.05], theta=0.1)
    # dt = 0.5 s for every sample after the first: (0.5 + 1.0) × 0.5
    assert rec.cum_disturbance_m == pytest.approx(0.75)
    assert rec.cum_tracking_error_m == pytest.approx(0.5 * (0.05 + 0.1 + 0.6 + 1.1 + 0.05))


def test_a_flight_inside_the_noise_floor_has_no_disturbance() -> None:
    rec = _record([0.0, 0.02, 0.08, 0.03], theta=0.09)
    assert rec.cum_disturbance_m == 0.0
    assert rec.cum_tracking_error_m > 0.0


def test_without_a_threshold_both_integrals_agree() -> None:
    rec = _record([0.0, 0.2, 0.4], theta=0.0)
    assert rec.cum_disturbance_m == pytest.approx(rec.cum_tracking_error_m)
