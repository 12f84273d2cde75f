"""AgentConfig: defaults, validation naming the field, resolved dict; the method registry."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dfm2.agent import (
    METHODS,
    AgentConfig,
    ExperienceAgent,
    make_agent,
    method_config,
    register_method,
)
from dfm2.library import DangerLibrary
from dfm2.perception import HotspotConfig

TABLE_I = {
    "droan-gl": ("none", False),
    "pro-active": ("anticipative-gaussian", False),
    "pro-active-avoid": ("anticipative-sphere", False),
    "dfm2-avoid-1.5": ("sphere", True),
    "dfm2-avoid-2.5": ("sphere", True),
    "dfm2": ("field", True),
}


def test_defaults_are_valid_and_resolve_to_plain_json() -> None:
    cfg = AgentConfig()
    assert cfg.match_threshold == HotspotConfig().threshold
    assert cfg.reasoner == "offline" and cfg.reasoner_latency_s is None
    assert cfg.anticipative_period_s == 4.0 and cfg.library_mode == "fresh"
    d = cfg.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert d["field"]["length_scale_bounds_m"] == [0.05, 5.0]  # nested config, tuples → lists
    assert d["default_length_scales_m"] == [0.8, 0.6]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("hazard_term", "laser"),
        ("library_mode", "forever"),
        ("sphere_radius_m", 0.0),
        ("w_hazard", -1.0),
        ("kappa", float("nan")),
        ("perception_every", 0),
        ("occupancy_pixel_stride", 1.5),
        ("match_threshold", 1.5),
        ("reasoner_latency_s", -0.1),
        ("fit_target", "mean"),
        ("fit_positions", "ideal"),
        ("default_length_scales_m", (0.8, 0.0)),
        ("method", " "),
        ("cruise_speed_mps", 0.0),
    ],
)
def test_bad_values_are_refused_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=f"^{field}:"):
        AgentConfig(**{field: value})


def test_with_overrides_replaces_fields_and_refuses_unknown_ones() -> None:
    cfg = AgentConfig().with_overrides(kappa=2.0, reasoner_latency_s=1.5)
    assert cfg.kappa == 2.0 and cfg.reasoner_latency_s == 1.5
    with pytest.raises(ValueError, match="^overrides: unknown AgentConfig field"):
        AgentConfig().with_overrides(kapa=2.0)


def test_the_six_methods_of_table_i() -> None:
    assert set(TABLE_I) <= set(METHODS)
    for name, (term, learns) in TABLE_I.items():
        cfg = method_config(name)
        assert (cfg.method, cfg.hazard_term, cfg.slow_loop) == (name, term, learns)
    assert method_config("dfm2-avoid-1.5").sphere_radius_m == 1.5
    assert method_config("dfm2-avoid-2.5").sphere_radius_m == 2.5
    assert method_config("pro-active").anticipative and not method_config("dfm2").anticipative
    assert not method_config("droan-gl").needs_perception


def test_make_agent_applies_overrides_and_geometry_only_needs_no_encoder() -> None:
    agent = make_agent("droan-gl", calibration_warmup_s=2.0)
    assert isinstance(agent, ExperienceAgent) and agent.name == "droan-gl"
    assert agent.config.calibration_warmup_s == 2.0
    assert agent.encoder is None and agent.slow is None and agent.reasoner is None
    with pytest.raises(ValueError, match="^method: unknown 'nope'; known: "):
        make_agent("nope")
    with pytest.raises(ValueError, match="^overrides:"):
        make_agent("dfm2", not_a_field=1)


def test_cruise_speed_scales_the_planner_primitives() -> None:
    default = make_agent("droan-gl").fast.planner.library
    assert sorted(set(default.config.speeds_mps)) == [0.0, 0.5, 1.0, 1.5]
    slow = make_agent("droan-gl", cruise_speed_mps=1.0).fast.planner.library
    np.testing.assert_allclose(sorted(set(slow.config.speeds_mps)), [0.0, 1 / 3, 2 / 3, 1.0])
    assert slow.speeds_mps.max() == pytest.approx(1.0)
    assert len(slow.speeds_mps) == len(default.speeds_mps)
    # a robot of another size gets a new planner at the same pace
    agent = make_agent("droan-gl", cruise_speed_mps=1.0)
    agent.fast.reset(None, perceive=False, robot_radius_m=0.4)
    assert agent.fast.planner.config.robot_radius_m == 0.4
    assert agent.fast.planner.library.speeds_mps.max() == pytest.approx(1.0)


def test_register_method_adds_a_user_method_and_refuses_duplicates() -> None:
    register_method("dfm2-cautious", lambda: AgentConfig(kappa=3.0), overwrite=True)
    try:
        cfg = method_config("dfm2-cautious")
        assert cfg.method == "dfm2-cautious" and cfg.kappa == 3.0
        with pytest.raises(ValueError, match="already registered"):
            register_method("dfm2-cautious", AgentConfig)
        register_method("broken", lambda: {"kappa": 1.0}, overwrite=True)
        with pytest.raises(ValueError, match="not an AgentConfig"):
            method_config("broken")
    finally:
        METHODS.pop("dfm2-cautious", None)
        METHODS.pop("broken", None)
    with pytest.raises(ValueError, match="^config_factory:"):
        register_method("x", 3)  # type: ignore[arg-type]


def test_a_given_library_needs_carry_mode() -> None:
    lib = DangerLibrary("geometry-only", 1)
    with pytest.raises(ValueError, match="^library: a given library is only used"):
        make_agent("droan-gl", components={"library": lib})
    agent = make_agent("droan-gl", library_mode="carry", components={"library": lib})
    assert agent.library is lib


def test_a_measured_model_latency_is_floored_and_a_fixed_one_is_kept() -> None:
    from dfm2.agent.config import simulated_latency_s

    assert AgentConfig().min_model_latency_s == 1.0
    assert simulated_latency_s(0.004, None, 1.0) == 1.0  # offline stand-in: not instant
    assert simulated_latency_s(2.7, None, 1.0) == 2.7  # a slow VLM keeps its own
    assert simulated_latency_s(0.004, 0.25, 1.0) == 0.25  # fixed by the user
    with pytest.raises(ValueError, match="min_model_latency_s"):
        AgentConfig(min_model_latency_s=-1.0)
