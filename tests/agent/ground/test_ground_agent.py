"""The wheeled robot's agent: gridded hazard term, APF corner repulsion, config errors,
and one learning mission (the covariance field is fitted by the same VoxelKernelField)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dfm2.agent.ground.agent import GroundAgentConfig, make_ground_agent
from dfm2.agent.ground.path import ApfConfig, densify, repel_corners
from dfm2.planning import GaussianHazardCost
from dfm2.planning.grid_cost import GridHazardCost
from dfm2.types import Observation, RobotState

HAZARD = GaussianHazardCost(np.array([[2.0, 0.5, 0.5]]), np.array([1.0]), np.array([1.0]))


def test_grid_matches_the_wrapped_term_and_its_gradient() -> None:
    grid = GridHazardCost(HAZARD, [0.0, 0.0], height_m=0.5, half_size_m=3.0, cell_m=0.1)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-2.5, 2.5, (200, 2)), np.full(200, 0.5)])
    assert np.allclose(grid.cost(pts), HAZARD.cost(pts), atol=5e-3)
    assert grid.cost(pts.reshape(20, 10, 3)).shape == (20, 10)
    far = np.array([[10.0, 0.0, 0.5], [0.0, 0.0, 2.0]])  # off the grid / another height
    assert np.allclose(grid.cost(far), HAZARD.cost(far))
    g = grid.gradient(np.array([[1.0, 0.5], [3.0, 0.5]]))
    assert g[0, 0] > 0 and g[1, 0] < 0  # uphill toward the hazard at x = 2
    assert grid.covers([0.0, 0.0], 2.0) and not grid.covers([2.5, 0.0], 1.0)
    with pytest.raises(ValueError, match="base"):
        GridHazardCost("nope", [0.0, 0.0], 0.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="center_xy"):
        GridHazardCost(HAZARD, [np.nan, 0.0], 0.5)
    with pytest.raises(ValueError, match="points"):
        grid.cost(np.zeros((3, 2)))


def test_corners_move_down_the_potential_within_limits() -> None:
    # an L turn at (2, 0) with a hazard on its outer side (the sheet on the far wall)
    ref = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 3.0]])
    hazard = GaussianHazardCost(np.array([[3.0, -1.0, 0.5]]), np.array([1.0]), np.array([0.05]))
    grid = GridHazardCost(hazard, [2.0, 0.0], 0.5, half_size_m=3.0, cell_m=0.1)
    cfg = ApfConfig(max_shift_m=0.8)
    out = repel_corners(ref, grid, 0.01, np.zeros((0, 2)), cfg)
    assert np.array_equal(out[[0, -1]], ref[[0, -1]])  # start and goal fixed
    move = out[1] - ref[1]
    assert move[0] < 0 and move[1] > 0  # toward the inner corner
    assert 0.7 < np.linalg.norm(move) <= 0.8  # saturating, capped
    wall = out[1][None] + 0.1  # a laser return right where the corner would go
    backed = repel_corners(ref, grid, 0.01, wall, cfg)
    assert np.linalg.norm(backed[1] - ref[1]) < 0.8
    flat = GridHazardCost(
        GaussianHazardCost(np.zeros((0, 3)), np.zeros(0), np.zeros(0)), [2.0, 0.0], 0.5
    )
    assert np.array_equal(repel_corners(ref, flat, 0.01, np.zeros((0, 2)), cfg), ref)
    assert len(densify(ref, 0.5)) == 11


def test_configs_and_bad_observations_name_the_argument() -> None:
    with pytest.raises(ValueError, match="^method:"):
        make_ground_agent("dfm2")
    with pytest.raises(ValueError, match="^hazard_weight:"):
        GroundAgentConfig(hazard_weight=-1.0)
    with pytest.raises(ValueError, match="^map_gate:"):
        GroundAgentConfig(map_gate=0.0)
    with pytest.raises(ValueError, match="^scale:"):
        ApfConfig(scale=float("nan"))
    with pytest.raises(ValueError, match="^hazard_cap:"):
        GroundAgentConfig(hazard_cap=0.0)
    with pytest.raises(ValueError, match="^stages:"):
        GroundAgentConfig(stages="dfm2")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^stages\.planner\.cruise_speed_mps:"):
        make_ground_agent("dwa", overrides={"stages.planner.cruise_speed_mps": -1.0})
    with pytest.raises(ValueError, match=r"^dwa\.max_speed_mps:"):
        GroundAgentConfig().with_overrides({"dwa.max_speed_mps": -1.0})
    agent = make_ground_agent("dwa")
    from dfm2.eval.corridor.mission import corridor_mission
    from dfm2.sim.ground.corridor_gen import generate_corridor

    agent.reset(corridor_mission(generate_corridor(1), 1.0))
    agent.start_mission(
        Observation(0.0, RobotState(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)))
    )
    nan_pose = RobotState(np.array([np.nan, 0.0, 0.0]), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="pose_xy_yaw"):
        agent.act(Observation(0.1, nan_pose))


@pytest.mark.slow
def test_a_mission_learns_a_cov_trace_field_with_the_shared_voxel_kernel_field(
    monkeypatch,
) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    from dfm2.disturbance import VoxelKernelField
    from dfm2.eval.corridor.mission import drive_corridor
    from dfm2.sim.ground.corridor_gen import generate_corridor
    from dfm2.sim.ground.world import GroundWorld

    scenario = generate_corridor(2)
    scenario = replace(scenario, camera=replace(scenario.camera, width_px=80, height_px=60))
    agent = make_ground_agent("dwa+dfm2")
    world = GroundWorld()
    try:
        run = drive_corridor(world, agent, scenario, seed=2, calibration_s=8.0)
    finally:
        world.close()
    assert run.result.outcome == "goal" and run.result.min_clearance_m > 0.2
    assert np.isfinite(run.theta) and run.degradation_time_s > 0
    summary = agent.summary()
    assert summary["signal"] == "cov_trace" and summary["calibrated"]
    ok = [e for e in summary["events"] if e.get("ok")]
    assert ok, summary["events"]
    assert ok[0]["cause"] in {x.label for x in scenario.surfaces}  # a sheet
    assert "wheeled robot" in ok[0]["narration"] and "pose uncertainty" in ok[0]["narration"]
    entries = list(agent.library)
    assert entries and all(e.signal_kind == "cov_trace" for e in entries)
    field = VoxelKernelField.from_params(entries[0].field, entries[0].cause_centers_m)
    assert field.is_fitted and field.intensity_ > 0
    near = np.array([[*entries[0].cause_centers_m.mean(axis=0)[:2], 0.5]])
    assert field.predict(near)[0] > field.offset_  # inflation predicted at the sheet


def test_ground_configs_round_trip_and_take_dotted_or_unique_leaf_overrides() -> None:
    import json

    from dfm2.agent.ground.agent import GROUND_METHODS

    for name, factory in GROUND_METHODS.items():
        cfg = factory()
        back = GroundAgentConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
        assert back == cfg, name
        assert cfg.stages.robot == "wheeled robot" and cfg.stages.perception.voxel_size_m == 0.25
    cfg = GroundAgentConfig().with_overrides({"dwa.max_speed_mps": 0.5}, map_gate=2.0)
    assert cfg.dwa.max_speed_mps == 0.5 and cfg.map_gate == 2.0
    assert (
        GroundAgentConfig().with_overrides(reasoner_latency_s=1.0).stages.reasoner.latency_s == 1.0
    )
    with pytest.raises(ValueError, match="'w_hazard' is ambiguous.*dwa.w_hazard"):
        GroundAgentConfig().with_overrides(w_hazard=1.0)
    with pytest.raises(ValueError, match=r"^dwa\.max_sped_mps: unknown key"):
        GroundAgentConfig.from_dict({"dwa": {"max_sped_mps": 1.0}})
    agent = make_ground_agent("dwa+dfm2", library_mode="carry", overrides={"hazard_cap": 2.0})
    assert agent.ground.hazard_cap == 2.0 and agent.config.library_mode == "carry"
    assert agent.summary()["config"]["stages"]["fit"]["field"]["length_scale_bounds_m"] == [
        0.2,
        2.5,
    ]
