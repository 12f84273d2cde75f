"""Primitive library: size, shapes and the rollout kinematics (first order and measured)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dfm2.planning import PrimitiveLibrary, PrimitiveLibraryConfig

P0 = np.array([1.0, -2.0, 1.5])


def FIRST_ORDER(**kwargs: float | None) -> PrimitiveLibraryConfig:  # noqa: N802
    """A library config with first-order loops on every axis (no measured table)."""
    return PrimitiveLibraryConfig(horizontal_step_response=None, **kwargs)


def test_default_library_has_at_least_100_primitives_and_batched_shapes() -> None:
    lib = PrimitiveLibrary()
    cfg = lib.config
    T = cfg.n_steps + 1
    assert lib.n_primitives >= 100
    r = lib.rollout(P0, np.zeros(3), 0.3)
    assert r.times_s.shape == (T,)
    for a in (r.positions_m, r.velocities_mps, r.commands_mps):
        assert a.shape == (lib.n_primitives, T, 3)
    np.testing.assert_allclose(r.positions_m[:, 0], np.tile(P0, (lib.n_primitives, 1)))
    assert len(lib.names) == len(set(lib.names)) == lib.n_primitives
    assert lib.names[lib.stop_index] == "stop" and lib.names[lib.rewind_index] == "rewind"
    assert lib.is_moving.sum() == lib.n_primitives - 2


def test_constant_velocity_primitive_travels_v_times_t() -> None:
    lib = PrimitiveLibrary()
    heading = 0.7
    i = next(k for k, n in enumerate(lib.names) if n == "v1.0_w+0.0_c+0.5_h+0.00")
    u = np.array([math.cos(heading), math.sin(heading), 0.5])
    r = lib.rollout(P0, u, heading)  # already flying the setpoint: no transient
    np.testing.assert_allclose(r.commands_mps[i], np.tile(u, (len(r.times_s), 1)), atol=1e-12)
    np.testing.assert_allclose(r.positions_m[i], P0 + r.times_s[:, None] * u, atol=1e-12)
    np.testing.assert_allclose(r.velocities_mps[i], np.tile(u, (len(r.times_s), 1)), atol=1e-12)


def test_response_lag_from_rest_matches_first_order_solution() -> None:
    tau = 0.4
    lib = PrimitiveLibrary(FIRST_ORDER(response_s=tau))
    i = lib.names.index("v1.5_w+0.0_c+0.0_h+0.00")
    r = lib.rollout(P0, np.zeros(3), 0.0)
    t = r.times_s
    np.testing.assert_allclose(r.velocities_mps[i, :, 0], 1.5 * (1 - np.exp(-t / tau)), atol=1e-12)
    x_expect = 1.5 * (t - tau * (1 - np.exp(-t / tau)))
    np.testing.assert_allclose(r.positions_m[i, :, 0] - P0[0], x_expect, atol=1e-12)
    np.testing.assert_allclose(r.positions_m[i, :, 1:], np.tile(P0[1:], (len(t), 1)), atol=1e-12)


def test_vertical_loop_has_its_own_time_constant() -> None:
    tau, tau_z = 0.5, 0.05
    lib = PrimitiveLibrary(FIRST_ORDER(response_s=tau, vertical_response_s=tau_z))
    i = lib.names.index("v1.5_w+0.0_c+0.5_h+0.00")
    r = lib.rollout(P0, np.zeros(3), 0.0)
    t = r.times_s
    np.testing.assert_allclose(r.velocities_mps[i, :, 0], 1.5 * (1 - np.exp(-t / tau)), atol=1e-12)
    np.testing.assert_allclose(
        r.velocities_mps[i, :, 2], 0.5 * (1 - np.exp(-t / tau_z)), atol=1e-12
    )
    z_expect = 0.5 * (t - tau_z * (1 - np.exp(-t / tau_z)))
    np.testing.assert_allclose(r.positions_m[i, :, 2] - P0[2], z_expect, atol=1e-12)
    same = PrimitiveLibrary(FIRST_ORDER(response_s=tau, vertical_response_s=None))
    rz = same.rollout(P0, np.zeros(3), 0.0)
    np.testing.assert_allclose(rz.velocities_mps[i, :, 2], 0.5 * (1 - np.exp(-t / tau)), atol=1e-12)


def test_yaw_rate_turns_the_heading_and_stop_and_rewind() -> None:
    lib = PrimitiveLibrary(FIRST_ORDER())
    v0 = np.array([1.0, 0.0, 0.0])
    r = lib.rollout(P0, v0, 0.0)
    i = lib.names.index("v1.0_w+0.6_c+0.0_h+0.00")
    heading = np.arctan2(r.commands_mps[i, :, 1], r.commands_mps[i, :, 0])
    np.testing.assert_allclose(heading, 0.6 * r.times_s, atol=1e-12)
    assert r.positions_m[i, -1, 1] - P0[1] > 0.3  # turned left
    # stop: setpoint 0, the robot coasts τ·v0 and halts
    np.testing.assert_allclose(r.commands_mps[lib.stop_index], 0.0)
    assert r.positions_m[lib.stop_index, -1, 0] - P0[0] == pytest.approx(0.5, abs=0.01)
    # rewind: back along the current velocity
    np.testing.assert_allclose(r.commands_mps[lib.rewind_index], np.tile([-0.5, 0, 0], (21, 1)))
    assert r.positions_m[lib.rewind_index, -1, 0] < r.positions_m[lib.stop_index, -1, 0] - 0.4
    # at rest the rewind goes back along the base heading
    r2 = lib.rollout(P0, np.zeros(3), math.pi / 2)
    np.testing.assert_allclose(r2.commands_mps[lib.rewind_index, 0], [0.0, -0.5, 0.0], atol=1e-12)


def test_hover_climb_rows_only_with_zero_speed() -> None:
    with_zero = PrimitiveLibrary()
    assert "hover_c+0.5" in with_zero.names and "hover_c-0.5" in with_zero.names
    without = PrimitiveLibrary(PrimitiveLibraryConfig(speeds_mps=(1.0,)))
    assert not any(n.startswith("hover") for n in without.names)
    assert without.n_primitives == 1 * 5 * 3 * 5 + 2


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"dt_s": 0.0}, "dt_s"),
        ({"horizon_s": 1.05}, "horizon_s"),
        ({"horizon_s": -1.0}, "horizon_s"),
        ({"speeds_mps": (-1.0, 1.0)}, "speeds_mps"),
        ({"speeds_mps": ()}, "speeds_mps"),
        ({"yaw_rates_radps": (float("nan"),)}, "yaw_rates_radps"),
        ({"response_s": 0.0}, "response_s"),
        ({"vertical_response_s": -1.0}, "vertical_response_s"),
        ({"rewind_speed_mps": -0.5}, "rewind_speed_mps"),
    ],
)
def test_bad_config_raises_naming_the_field(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        PrimitiveLibraryConfig(**kwargs)


def test_bad_rollout_inputs_raise_naming_the_argument() -> None:
    lib = PrimitiveLibrary()
    with pytest.raises(ValueError, match="position_m"):
        lib.rollout([0.0, 0.0], np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="velocity_mps"):
        lib.rollout(P0, [np.nan, 0.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="base_heading_rad"):
        lib.rollout(P0, np.zeros(3), float("inf"))
