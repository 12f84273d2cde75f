"""Step-response models, command history and the superposed rollout."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dfm2.planning import PrimitiveLibrary, PrimitiveLibraryConfig
from dfm2.planning.response import QUADX_HORIZONTAL, CommandHistory, StepResponse

P0 = np.array([0.0, 0.0, 1.5])
STRAIGHT = "v1.5_w+0.0_c+0.0_h+0.00"


def test_first_order_response_is_the_closed_form() -> None:
    r = StepResponse.first_order(0.4)
    t = np.array([-1.0, 0.0, 0.3, 2.0])
    np.testing.assert_allclose(r.velocity(t), [0, 0, 1 - math.exp(-0.75), 1 - math.exp(-5)])
    np.testing.assert_allclose(r.distance(t)[2], 0.3 - 0.4 * (1 - math.exp(-0.75)))
    assert r.distance(-1.0) == 0.0 and r.settle_s == pytest.approx(4.0)


def test_measured_table_distance_is_the_integral_of_its_velocity() -> None:
    r = StepResponse(samples=(0.0, 0.1, 0.5, 0.9, 1.1, 1.0), dt_s=0.1)
    fine = np.linspace(0.0, 0.8, 8001)
    numeric = np.concatenate(
        [[0.0], np.cumsum(0.5 * np.diff(fine) * (r.velocity(fine)[1:] + r.velocity(fine)[:-1]))]
    )
    np.testing.assert_allclose(r.distance(fine), numeric, atol=1e-7)
    assert r.velocity(5.0) == 1.0  # settled after the table
    assert r.distance(0.8) == pytest.approx(r.distance(0.5) + 0.3)


def test_from_step_test_removes_the_initial_level_and_resamples() -> None:
    t = np.linspace(-0.2, 3.0, 65)
    v = 0.1 + 2.0 * np.clip(t, 0, None) / 3.0  # ramp to the 2 m/s step (+ 0.1 offset)
    r = StepResponse.from_step_test(t, v, 2.0, dt_s=0.5, source="ramp")
    np.testing.assert_allclose(r.samples, np.arange(7) * 0.5 / 3.0, atol=1e-6)
    assert r.source == "ramp"


@pytest.mark.parametrize(
    ("times", "velocity", "step", "match"),
    [
        ([0.0, 1.0, 0.5], [0.0, 1.0, 1.0], 1.0, "times_s"),
        ([0.0, 1.0], [0.0, 1.0, 1.0], 1.0, "velocity_mps"),
        ([0.0, 1.0], [0.0, 1.0], 0.0, "step_mps"),
        ([0.0, 1.0], [0.0, 0.5], 1.0, "settled"),
        ([0.0, 1.0], [0.0, float("nan")], 1.0, "velocity_mps"),
    ],
)
def test_bad_step_test_is_named(times: list, velocity: list, step: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        StepResponse.from_step_test(times, velocity, step, dt_s=0.5)


def test_bad_response_definitions_are_named() -> None:
    with pytest.raises(ValueError, match="exactly one"):
        StepResponse()
    with pytest.raises(ValueError, match="tau_s"):
        StepResponse(tau_s=-1.0)
    with pytest.raises(ValueError, match="start at 0"):
        StepResponse(samples=(0.2, 1.0))
    with pytest.raises(ValueError, match="horizontal_step_response"):
        PrimitiveLibraryConfig(horizontal_step_response=0.5)  # type: ignore[arg-type]


def test_json_round_trip_and_a_corrupt_file_names_the_file(tmp_path) -> None:
    path = tmp_path / "resp.json"
    QUADX_HORIZONTAL.to_json(path)
    assert StepResponse.from_json(path) == QUADX_HORIZONTAL
    path.write_text(json.dumps({"dt_s": 0.05}))
    with pytest.raises(ValueError, match="resp.json"):
        StepResponse.from_json(path)
    path.write_text("{not json")
    with pytest.raises(ValueError, match="resp.json"):
        StepResponse.from_json(path)


def test_packaged_quadx_table_has_dead_time_and_overshoot() -> None:
    s = QUADX_HORIZONTAL.velocity([0.2, 1.0, 3.0])
    assert s[0] < 0.15 and 0.7 < s[1] < 0.9 and s[2] > 1.1
    assert "QuadX" in QUADX_HORIZONTAL.source


def test_history_folds_settled_commands_into_one_level() -> None:
    h = CommandHistory(memory_s=1.0)
    assert h.steps(0.0)[2] is None
    for k in range(30):
        h.record(0.1 * k, [1.0 if k >= 5 else 0.0, 0.0, 0.0], [0.2, 0.0, 0.0])
    ages, changes, settled = h.steps(3.0)
    assert len(h) <= 11 and np.all(ages <= 1.0 + 1e-9)
    np.testing.assert_allclose(settled, [1.0, 0.0, 0.0])  # the step at 0.5 s has settled
    np.testing.assert_allclose(changes, 0.0)
    with pytest.raises(ValueError, match="backwards"):
        h.record(1.0, np.zeros(3), np.zeros(3))


def test_first_order_rollout_with_history_is_exact_from_a_disturbed_velocity() -> None:
    tau = 0.5
    lib = PrimitiveLibrary(PrimitiveLibraryConfig(horizontal_step_response=None, response_s=tau))
    h = lib.new_history()
    for k in range(7):  # a 1.5 m/s setpoint sent from t = 0, at 0.1 s ticks
        h.record(0.1 * k, [1.5, 0.0, 0.0], [0.0, 0.0, 0.0])
    v_obs = np.array([0.9, 0.2, 0.0])  # a gust: not what the commands predict
    r = lib.rollout(P0, v_obs, 0.0, h, t_s=0.7)
    i, t = lib.names.index(STRAIGHT), r.times_s
    e = np.exp(-t / tau)[:, None]
    u = np.array([1.5, 0.0, 0.0])
    np.testing.assert_allclose(r.velocities_mps[i], v_obs * e + u * (1 - e), atol=1e-12)
    x = P0 + u * t[:, None] + (v_obs - u) * tau * (1 - e)
    np.testing.assert_allclose(r.positions_m[i], x, atol=1e-12)


def test_measured_rollout_continues_the_step_already_under_way() -> None:
    lib = PrimitiveLibrary()
    h = lib.new_history()
    h.record(0.0, [1.5, 0.0, 0.0], [0.0, 0.0, 0.0])  # step sent 1 s ago from hover
    v_now = np.array([1.5 * float(QUADX_HORIZONTAL.velocity(1.0)), 0.0, 0.0])
    r = lib.rollout(P0, v_now, 0.0, h, t_s=1.0)
    i, t = lib.names.index(STRAIGHT), r.times_s
    s = QUADX_HORIZONTAL
    np.testing.assert_allclose(r.velocities_mps[i, :, 0], 1.5 * s.velocity(1.0 + t), atol=1e-12)
    dx = 1.5 * (s.distance(1.0 + t) - s.distance(1.0))
    np.testing.assert_allclose(r.positions_m[i, :, 0] - P0[0], dx, atol=1e-12)
    # without the history the same state reads as steady at v_now: a different plan
    steady = lib.rollout(P0, v_now, 0.0)
    assert abs(steady.positions_m[i, -1, 0] - r.positions_m[i, -1, 0]) > 0.2
